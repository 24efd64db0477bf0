"""Tracking of Task 2's optimal trajectory (Tasks 3 to 5): shared pieces.

- ``Nominal``: the optimal trajectory ``(x_opt, u_opt)`` and its Jacobians.
- ``tvlqr_gains``: the TV-LQR of Task 3 along it (Riccati from ``P_{N-1} = QT``).
- ``simulate``: a closed loop on the non-linear plant, for a controller given
  as a gain sequence (compiled rollout) or as a step-by-step callable (MPC).
- ``metrics``: largest, final and last-5-seconds errors, settling time, and the
  largest violation of the torque bounds.
- Perturbations (``report`` vectors, seeded draws from ``U[0, 0.5]^4``), the
  torque-pulse and mass-mismatch scenarios, and the robustness study.

Errors are ``e_t = x_t - x_opt_t`` ``(N, 4)`` and ``du_t = u_t - u_opt_t`` ``(N-1,)``.
"""

import dataclasses
import pathlib
import time
from typing import NamedTuple

import numpy as np

import dynamics
import optimal_trajectory
import results_io
from dynamics import NX, PARAMETER_SETS
from equilibrium import equilibria
from ltv_solver_LQR import solve_lqr
from optimal_trajectory import TASK2_WEIGHTS
from reference_curve import horizon_samples

REPORT_PERTURBATIONS = {
    "task3": np.array([0.441, 0.055, 0.413, 0.123]),
    "task4": np.array([0.286, 0.452, 0.402, 0.247]),
}
PERTURBATION_HIGH = 0.5  # delta ~ U[0, PERTURBATION_HIGH]^4
SUCCESS_TOL = 1e-3  # success: largest |e| over the last SUCCESS_WINDOW seconds below this
SUCCESS_WINDOW = 5.0  # [s]
SETTLING_FRACTION = 0.02  # settling: |e| stays below 2 % of its largest value
U_BOUNDS_SET1 = (-1.5, 15.0)  # torque bounds of the report for Set 1 [N m]
TASK3_WEIGHTS = TASK2_WEIGHTS  # the report retains Task 2's weights for the TV-LQR
MPC_WEIGHTS = dict(Q=(200.0, 200.0, 1.0, 1.0), R=0.1)


@dataclasses.dataclass
class Nominal:
    """Task 2's optimum and its linearization. Shapes: ``x (N, 4)``, ``u (N-1,)``."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    param_set: int
    dt: float
    A: np.ndarray = dataclasses.field(init=False)  # (N-1, 4, 4)
    B: np.ndarray = dataclasses.field(init=False)  # (N-1, 4, 1)

    def __post_init__(self):
        self.params = PARAMETER_SETS[self.param_set]
        self.A, self.B = dynamics.jacobians(self.x[:-1], self.u, self.params, self.dt)

    @classmethod
    def from_results(cls, data):
        """From a Task 2 result file's arrays."""
        return cls(t=data["t"], x=data["x"], u=data["u"], param_set=int(data["param_set"]), dt=float(data["dt"]))

    @classmethod
    def load(cls, results_dir, param_set=1, dt=0.005, T=30.5, log=print):
        """Task 2's optimum from ``results_dir/task2.npz``, recomputed when missing or stale
        (``optimal_trajectory.nominal``)."""
        data, _ = optimal_trajectory.nominal(results_dir, param_set, dt, T, log)
        return cls.from_results(data)

    @property
    def T(self):
        """Number of steps ``N - 1``."""
        return self.u.shape[0]

    def head(self, steps):
        """The first ``steps`` steps of this nominal (its Jacobians included)."""
        part = dataclasses.replace(self, t=self.t[: steps + 1], x=self.x[: steps + 1], u=self.u[:steps])
        return part


def default_bounds(param_set):
    """Torque bounds ``(u_min, u_max)``: the report's for Set 1, scaled with ``u_eq2`` for the others."""
    _, (_, u_eq2) = equilibria(PARAMETER_SETS[param_set])
    _, (_, u_eq2_set1) = equilibria(PARAMETER_SETS[1])
    scale = u_eq2 / u_eq2_set1
    return U_BOUNDS_SET1[0] * scale, U_BOUNDS_SET1[1] * scale


def tvlqr_gains(nominal, Q, R, QT):
    """TV-LQR gains ``K (N-1, 1, 4)`` along the nominal, ``u = u_opt + K (x - x_opt)``."""
    return solve_lqr(nominal.A, nominal.B, Q, R, QT).K


def task3_gains(nominal):
    """Task 3's TV-LQR: Task 2's weights, ``P_{N-1} = QT = Q``. ``K (N-1, 1, 4)``."""
    Q = np.diag(TASK3_WEIGHTS["Q"])
    return tvlqr_gains(nominal, Q, np.array([[TASK3_WEIGHTS["R"]]]), Q)


def perturbation(choice, task, seed=0):
    """``delta (4,)`` of a command line's ``--perturbation``.

    ``choice`` is ``"report"`` (the report's vector of ``task``, ``"task3"``
    or ``"task4"``), ``"random"`` (a draw from ``U[0, 0.5]^4`` with ``seed``)
    or four numbers.
    """
    if choice == "report":
        return REPORT_PERTURBATIONS[task].copy()
    if choice == "random":
        return np.random.default_rng(seed).uniform(0.0, PERTURBATION_HIGH, NX)
    delta = np.asarray(choice, dtype=float)
    if delta.shape != (NX,) or not np.all(np.isfinite(delta)):
        raise ValueError(f"perturbation must be four finite numbers, got {choice!r}")
    return delta


def trial_perturbations(n, seed=0):
    """``n`` seeded perturbations ``(n, 4)`` from ``U[0, 0.5]^4``."""
    return np.random.default_rng(seed).uniform(0.0, PERTURBATION_HIGH, (n, NX))


def torque_pulse(nominal, start=13.0, duration=0.2, amplitude=3.0):
    """A torque disturbance ``w (N-1,)``: ``amplitude`` N m on ``[start, start + duration)`` s."""
    t = nominal.t[:-1]
    return np.where((t >= start) & (t < start + duration - 1e-12), amplitude, 0.0)


class Closed(NamedTuple):
    """A closed-loop simulation."""

    x: np.ndarray  # (N, 4) states
    u: np.ndarray  # (N-1,) commanded torques
    step_time_s: np.ndarray  # (N-1,) time of each controller call (zeros for a gain sequence)
    status: np.ndarray  # (N-1,) controller status per step (0 = ok)


def simulate_gains(nominal, K, delta, plant=None, disturbance=None):
    """Closed loop of ``u_t = u_opt_t + K_t (x_t - x_opt_t)`` on the plant, compiled.

    ``plant`` is the plant's ``Params`` (default: the model's); ``disturbance``
    ``w (N-1,)`` a torque added by the plant.
    """
    plant = nominal.params if plant is None else plant
    x0 = nominal.x[0] + delta
    x, u = dynamics.closed_loop_rollout(x0, nominal.x, nominal.u, K, plant, nominal.dt, disturbance=disturbance)
    return Closed(x, u, np.zeros(nominal.T), np.zeros(nominal.T, dtype=int))


def simulate_controller(nominal, controller, delta, plant=None, disturbance=None):
    """Closed loop of a step-by-step controller on the non-linear plant.

    ``controller(t, dx) -> (u, status)`` gives the torque at step ``t`` from
    the error ``dx = x_t - x_opt_t``; the plant receives ``u + w_t``. Each
    call is timed.
    """
    plant = nominal.params if plant is None else plant
    step = dynamics.model(plant, nominal.dt).buffered("step")
    T = nominal.T
    x = np.empty((T + 1, NX))
    u = np.empty(T)
    times = np.empty(T)
    status = np.empty(T, dtype=int)
    w = np.zeros(T) if disturbance is None else disturbance
    x[0] = nominal.x[0] + delta
    clock = time.perf_counter
    for t in range(T):
        dx = x[t] - nominal.x[t]
        t0 = clock()
        u[t], status[t] = controller(t, dx)
        times[t] = clock() - t0
        (x[t + 1],) = step(x[t], u[t] + w[t])
    return Closed(x, u, times, status)


class Metrics(NamedTuple):
    """Tracking quality of one closed loop. Errors are infinity norms over the state [rad, rad/s]."""

    max_error: float  # max_t |e_t|
    final_error: float  # |e_{N-1}|
    last_window_error: float  # max |e_t| over the last SUCCESS_WINDOW seconds
    settling_time: float  # [s] from which |e_t| <= SETTLING_FRACTION max |e|; inf if never
    bound_violation: float  # [N m] max(u - u_max, u_min - u, 0)
    success: bool  # last_window_error < SUCCESS_TOL

    def line(self):
        return (f"max |e| = {self.max_error:.4g}, final |e| = {self.final_error:.3e}, "
                f"max |e| over the last {SUCCESS_WINDOW:g} s = {self.last_window_error:.3e}, "
                f"settling time (2 %) = {self.settling_time:.3f} s, bound violation = {self.bound_violation:.3g} N m")


def metrics(nominal, closed, u_min=-np.inf, u_max=np.inf):
    """``Metrics`` of ``closed`` against the nominal."""
    e = np.abs(closed.x - nominal.x).max(axis=1)
    if not np.all(np.isfinite(e)):
        return Metrics(np.inf, np.inf, np.inf, np.inf, np.inf, False)
    t = nominal.t
    last = e[t >= t[-1] - SUCCESS_WINDOW].max()
    above = np.nonzero(e > SETTLING_FRACTION * e.max())[0]
    settling = 0.0 if len(above) == 0 else (t[above[-1] + 1] if above[-1] + 1 < len(t) else np.inf)
    violation = max(0.0, float(np.max(closed.u - u_max)), float(np.max(u_min - closed.u)))
    return Metrics(float(e.max()), float(e[-1]), float(last), float(settling), violation, bool(last < SUCCESS_TOL))


def error_norms(nominal, closed):
    """``|e_t|_inf`` ``(N,)``."""
    return np.abs(closed.x - nominal.x).max(axis=1)


class TrialSummary(NamedTuple):
    """Robustness study of one controller over ``n`` perturbations."""

    name: str
    success_rate: float  # fraction of trials with success
    worst_error: float  # max over trials of the largest error
    worst_last_window_error: float
    max_bound_violation: float  # [N m]
    error_norms: np.ndarray  # (n, N) |e_t| of every trial
    fallbacks: int  # MPC fallbacks over all trials (0 for TV-LQR)

    def line(self):
        return (f"{self.name}: success {100 * self.success_rate:.1f} % (max |e| over the last {SUCCESS_WINDOW:g} s "
                f"< {SUCCESS_TOL:g}), worst max |e| = {self.worst_error:.4g}, worst last-window |e| = "
                f"{self.worst_last_window_error:.3e}, largest bound violation = {self.max_bound_violation:.3g} N m, "
                f"fallbacks = {self.fallbacks}")


def robustness(nominal, controllers, n, seed=0, u_min=-np.inf, u_max=np.inf, log=print):
    """Run every controller from ``n`` seeded perturbations ``U[0, 0.5]^4``.

    ``controllers`` maps a name to ``simulate(delta) -> Closed``. Returns a
    list of ``TrialSummary`` in the order of ``controllers``.
    """
    deltas = trial_perturbations(n, seed)
    out = []
    for name, simulate in controllers.items():
        t0 = time.perf_counter()
        runs = [simulate(delta) for delta in deltas]
        ms = [metrics(nominal, run, u_min, u_max) for run in runs]
        summary = TrialSummary(
            name=name,
            success_rate=float(np.mean([m.success for m in ms])),
            worst_error=max(m.max_error for m in ms),
            worst_last_window_error=max(m.last_window_error for m in ms),
            max_bound_violation=max(m.bound_violation for m in ms),
            error_norms=np.array([error_norms(nominal, run) for run in runs]),
            fallbacks=int(sum(np.count_nonzero(run.status) for run in runs)),
        )
        log(summary.line() + f" ({n} trials, {time.perf_counter() - t0:.2f} s)")
        out.append(summary)
    return out


def run_scenarios(nominal, simulators, pulse=False, mass_mismatch=None, u_min=-np.inf, u_max=np.inf, log=print):
    """The optional disturbance scenarios, from ``x_opt_0`` (no initial perturbation).

    ``simulators`` maps a controller name to ``simulate(delta, plant, w) ->
    Closed``. ``pulse``: +3 N m for 0.2 s at t = 13 s (scaled with the
    horizon). ``mass_mismatch``: the plant's masses and inertias are larger by
    this fraction. Returns ``{(scenario, name): Metrics}``.
    """
    out = {}
    cases = []
    if pulse:
        start = optimal_trajectory.smooth_window(len(nominal.t) * nominal.dt)[0]  # 13 s of 30.5 s
        cases.append((f"torque pulse +3 N m on [{start:.2f}, {start + 0.2:.2f}) s",
                      None, torque_pulse(nominal, start=start)))
    if mass_mismatch is not None:
        cases.append((f"plant masses and inertias x{1 + mass_mismatch:g}",
                      nominal.params.scaled_masses(1 + mass_mismatch), None))
    for label, plant, w in cases:
        for name, simulate in simulators.items():
            m = metrics(nominal, simulate(np.zeros(NX), plant, w), u_min, u_max)
            log(f"  {label}, {name}: {m.line()}")
            out[(label, name)] = m
    return out


def load_or_rerun(name, keys, rerun, results_dir, param_set=1, dt=0.005, T=30.5, log=print):
    """The arrays of ``results_dir/<name>.npz`` (Task 3 or 4), for the animation.

    When the file is missing, corrupt, made for another parameter set, ``dt``
    or horizon, or tracks another nominal than the current ``task2.npz``, it
    says so in one line and calls ``rerun(argv)`` (the task's ``main``) with
    the defaults and no figures.
    """
    path = pathlib.Path(results_dir) / f"{name}.npz"
    N = horizon_samples(T, dt)
    data, reason = results_io.load(path, keys, param_set, dt, N)
    nominal_data, recomputed = optimal_trajectory.nominal(results_dir, param_set, dt, T, log)
    if data is not None and (recomputed or not np.array_equal(data["x_opt"], nominal_data["x"])):
        data, reason = None, f"{path} tracks another nominal than {pathlib.Path(results_dir) / 'task2.npz'}"
    if data is None:
        log(f"rerunning {name}: {reason}")
        rerun(["--set", str(param_set), "--dt", repr(dt), "--T", repr(T), "--results", str(results_dir),
               "--no-plots"])
        data, reason = results_io.load(path, keys, param_set, dt, N)
        if data is None:
            raise RuntimeError(f"could not read back {path}: {reason}")
    return data
