"""Tracking Task 2's optimum (Tasks 3 to 5): the nominal, closed loops, metrics, statuses, studies.

- ``Nominal``: plain data, the optimal trajectory ``(x_opt, u_opt)`` and the
  model it was computed on; ``linearize(nominal)`` gives its Jacobians.
- ``tvlqr``: the TV-LQR along it; ``GainController`` applies its gains.
- ``simulate``: closed loops on the non-linear plant for a batch of initial
  states, with any controller ``controller(t, dx) -> (u, status)``;
  ``simulate_gains`` is the compiled path of a gain sequence.
- ``metrics``: largest, final and last-window errors, settling time, bound
  violation, and the status ``settled`` / ``not_settled`` / ``diverged``.
- Scenarios (a torque pulse, a heavier plant) and the robustness trials.

Errors are ``e_t = x_t - x_opt_t`` ``(N, 4)`` and ``du_t = u_t - u_opt_t``
``(N-1,)``; their norms are infinity norms over the state [rad, rad/s].

Statuses of a closed loop:

- ``diverged``: the state becomes non-finite, or ``|e_t|`` exceeds
  ``divergence_bound(e_0) = max(pi, 10 |e_0|)`` (ten times the initial error,
  and at least half a turn). The simulation of that loop stops there.
- ``not_settled``: ``max |e_t|`` over the last ``settle_window`` seconds is
  above ``settle_tol`` (default 1e-3 over 5 s): the controller works but is
  slow for this tuning.
- ``settled`` otherwise.
"""

import dataclasses
import math
import os
import time
from typing import NamedTuple

import numpy as np

import console
import dynamics
from dynamics import NX
from equilibrium import equilibria
from errors import InputError, NumericalError
from ltv_solver_LQR import solve_lqr

STATUSES = ("settled", "not_settled", "diverged")
SETTLING_FRACTION = 0.02  # settling time: from when |e_t| stays below 2 % of its largest value
DIVERGENCE_FACTOR = 10.0  # diverged: |e_t| above this many times |e_0| ...
DIVERGENCE_FLOOR = math.pi  # ... and above half a turn [rad]
ACTIVE_TOL = 1e-9  # [N m] a commanded torque this close to a bound has the bound active


@dataclasses.dataclass(frozen=True)
class Nominal:
    """Task 2's optimum: ``t (N,)``, ``x (N, 4)``, ``u (N-1,)`` on the model ``(params, dt, method)``.

    ``fingerprint`` identifies the result it came from (``results_io.content_fingerprint``).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    params: dynamics.Params
    dt: float
    method: str = "euler"
    fingerprint: str = ""

    @property
    def steps(self):
        """Number of steps ``N - 1``."""
        return self.u.shape[0]

    @property
    def model(self):
        return dynamics.model(self.params, self.dt, self.method)

    def head(self, steps):
        """The first ``steps`` steps of this nominal."""
        return dataclasses.replace(self, t=self.t[: steps + 1], x=self.x[: steps + 1], u=self.u[:steps])


class Linearization(NamedTuple):
    """Jacobians of the step along a nominal, and the final equilibrium that pads windows past its end."""

    A: np.ndarray  # (N-1, 4, 4)
    B: np.ndarray  # (N-1, 4, 1)
    A_end: np.ndarray  # (4, 4) at the final equilibrium (x_eq2, u_eq2)
    B_end: np.ndarray  # (4, 1)
    u_end: float  # u_eq2 [N m]


def linearize(nominal):
    """The ``Linearization`` of ``nominal``."""
    A, B = dynamics.jacobians(nominal.x[:-1], nominal.u, nominal.params, nominal.dt, nominal.method)
    _, (x_eq2, u_eq2) = equilibria(nominal.params)
    A_end, B_end = dynamics.jacobians(x_eq2, u_eq2, nominal.params, nominal.dt, nominal.method)
    return Linearization(A, B, A_end, B_end, u_eq2)


def tvlqr(lin, Q, R, QT):
    """The TV-LQR ``LQRSolution`` along ``lin`` (Riccati backward from ``P_{N-1} = QT``)."""
    return solve_lqr(lin.A, lin.B, Q, R, QT)


def torque_bounds(params, u_min=None, u_max=None, reference=None):
    """``(u_min, u_max)``: the given ones, or the report's Set 1 bounds scaled with ``u_eq2``.

    ``reference`` is ``(u_min, u_max)`` for Set 1 (``config.U_BOUNDS_SET1``). Raises ``InputError``
    when ``u_min >= u_max``.
    """
    if u_min is None or u_max is None:
        _, (_, u_eq2) = equilibria(params)
        _, (_, u_eq2_set1) = equilibria(dynamics.PARAMETER_SETS[1])
        scale = u_eq2 / u_eq2_set1
        u_min = reference[0] * scale if u_min is None else u_min
        u_max = reference[1] * scale if u_max is None else u_max
    if not u_min < u_max:
        raise InputError(f"u_min must be below u_max, got {u_min:g} >= {u_max:g}")
    return float(u_min), float(u_max)


def bounds_warning(nominal, u_min, u_max, u_end=None):
    """One line when the bounds cannot hold the nominal torque somewhere, else ``None``.

    Names the first step where ``u_opt`` (or, past the end, the final equilibrium's ``u_end``)
    lies outside ``[u_min, u_max]``, and the torque needed there.
    """
    u = nominal.u if u_end is None else np.append(nominal.u, u_end)
    outside = np.flatnonzero((u < u_min) | (u > u_max))
    if len(outside) == 0:
        return None
    k = int(outside[0])
    where = f"step {k} ({k * nominal.dt:.2f} s)" if k < nominal.steps else "the final equilibrium"
    return (f"warning: the nominal torque leaves [{u_min:g}, {u_max:g}] N m at {where}: {u[k]:.4g} N m, "
            f"{len(outside)} steps")


def plant_params(params, mass_mismatch=None, stiffness_mismatch=None, friction_mismatch=None):
    """The plant: ``params`` with masses and inertias, the stiffness ``k`` and the frictions ``f1, f2``
    larger by the given fractions (``None`` or 0: as modelled)."""
    for name, value in (("mass_mismatch", mass_mismatch), ("stiffness_mismatch", stiffness_mismatch),
                        ("friction_mismatch", friction_mismatch)):
        if value is not None and not value > -1:
            raise InputError(f"{name} must be above -1, got {value!r}")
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


def sensing_of(config, nominal, lin):
    """The ``Sensing`` of ``config`` (measurement, noises, Kalman filter), or ``None`` for exact states."""
    from config import KF_NOISE_FLOOR
    from estimator import kalman_gains, output_matrix

    s = config.tracking
    if s.measure == "full" and s.noise is None and s.torque_noise == 0 and not s.uses_estimator:
        return None
    C = output_matrix(s.measure)
    gains = None
    if s.uses_estimator:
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
        gains = kalman_gains(lin.A, lin.B, C, W, V, P0, disturbance=s.offset_free)
    return Sensing(C, s.sigmas("noise"), s.torque_noise, gains, nominal.model, s.seed)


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


class GainController:
    """``u_t = u_opt_t + K_t dx - shift``, for ``dx (4,)`` or a batch ``(n, 4)``; status always 0.

    ``shift`` is the offset-free filter's estimate of the input disturbance (default 0).
    """

    def __init__(self, u_nom, K):
        self.u_nom = np.asarray(u_nom, dtype=float)
        self.K = np.asarray(K, dtype=float).reshape(-1, NX)

    def __call__(self, t, dx, shift=None):
        if np.ndim(dx) == 1:
            return float(self.u_nom[t] + self.K[t] @ dx - (0.0 if shift is None else shift)), 0
        u = self.u_nom[t] + dx @ self.K[t]
        return (u if shift is None else u - shift), np.zeros(dx.shape[0], dtype=int)


class Closed(NamedTuple):
    """Closed loops: one (``x (N, 4)``) or a batch (``x (n, N, 4)``)."""

    x: np.ndarray  # states; NaN after a loop diverged
    u: np.ndarray  # (..., N-1) the torque that acts on the plant (commanded + disturbance + torque noise)
    step_time_s: np.ndarray  # (N-1,) time of each controller call (zeros for the compiled gain path)
    status: np.ndarray  # (..., N-1) controller status per step (0 = ok)
    diverged_at: np.ndarray  # (...) step at which the loop diverged, -1 if never
    u_cmd: np.ndarray = None  # (..., N-1) the torque the controller commanded (default: u)
    e_hat: np.ndarray = None  # (..., N-1, 4) the estimated error the controller acted on (estimator only)
    d_hat: np.ndarray = None  # (..., N-1) the estimated input disturbance [N m] (offset-free only)

    @property
    def commanded(self):
        """The torque the controller commanded: the one its bounds apply to (``u`` when nothing is added)."""
        return self.u if self.u_cmd is None else self.u_cmd

    def bound_active(self, u_min, u_max):
        """Per step, whether the commanded torque sits on a bound (within ``ACTIVE_TOL``)."""
        u = self.commanded
        return (np.abs(u - u_min) <= ACTIVE_TOL) | (np.abs(u - u_max) <= ACTIVE_TOL)


class Sensing(NamedTuple):
    """What the controller sees and what else disturbs the plant (issue of real conditions).

    ``C (m, 4)`` the measured states; ``noise (m,)`` the sigma of their noise;
    ``torque_noise`` the sigma [N m] of a noise the plant adds to the torque;
    ``gains`` the Kalman filter's ``estimator.FilterGains`` or ``None`` (the
    controller then sees the measured state itself, which needs ``C = I``);
    ``model`` the controller's model, which the filter predicts with; ``seed``
    of the noises (loop ``i`` of a batch draws from ``(seed, i)``).
    """

    C: np.ndarray
    noise: np.ndarray
    torque_noise: float
    gains: object
    model: object
    seed: int = 0


def divergence_bound(e0_norm):
    """``max(pi, 10 |e_0|)``: an error norm past this means the loop diverged."""
    return max(DIVERGENCE_FLOOR, DIVERGENCE_FACTOR * float(e0_norm))


def _noises(sensing, ids, steps):
    """Seeded measurement noises ``(n, steps, m)`` and torque noises ``(n, steps)``; loop ``i`` draws from
    ``(seed, ids[i])``, so a trial's noise does not depend on how the trials are split."""
    m, n = sensing.C.shape[0], len(ids)
    v, w = np.zeros((n, steps, m)), np.zeros((n, steps))
    for i, trial in enumerate(ids):
        rng = np.random.default_rng([sensing.seed, int(trial)])
        v[i] = rng.standard_normal((steps, m)) * sensing.noise
        w[i] = rng.standard_normal(steps) * sensing.torque_noise
    return v, w


def simulate(nominal, controller, x0, plant=None, disturbance=None, sensing=None, ids=None):
    """Closed loops of ``controller(t, dx, shift) -> (u, status)`` on the non-linear plant.

    ``x0 (4,)`` or ``(n, 4)``; ``plant`` the plant's ``Params`` (default the
    nominal's); ``disturbance`` ``w (N-1,)`` or ``(n, N-1)`` a torque the plant
    adds; ``sensing`` a ``Sensing`` (default: the controller sees the exact
    state). The controller gets the (estimated) error and, with the offset-free
    filter, the estimated input disturbance as ``shift``. ``ids (n,)`` numbers
    the loops for their noise seeds (default ``0 .. n-1``). A loop whose error
    passes ``divergence_bound`` stops there (its later states are NaN).
    Returns ``Closed`` with the shapes of ``x0``.
    """
    single = np.ndim(x0) == 1
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    n, steps = x0.shape[0], nominal.steps
    plant = nominal.params if plant is None else plant
    mdl = dynamics.model(plant, nominal.dt, nominal.method)
    step = mdl.sweep("step")
    w = np.zeros((n, steps)) if disturbance is None else np.asarray(disturbance, dtype=float)
    w = np.broadcast_to(w, (n, steps))
    x = np.full((n, steps + 1, NX), np.nan)
    u_cmd = np.full((n, steps), np.nan)
    status = np.zeros((n, steps), dtype=int)
    times = np.zeros(steps)
    diverged_at = np.full(n, -1)
    x[:, 0] = x0
    bound = np.array([divergence_bound(np.abs(e).max()) for e in x0 - nominal.x[0]])
    estimating = sensing is not None and sensing.gains is not None
    if sensing is not None:
        v, w_noise = _noises(sensing, np.arange(n) if ids is None else np.asarray(ids), steps)
        w = w + w_noise
        C = sensing.C
        if not estimating and C.shape[0] != NX:
            raise InputError("without the estimator the controller must measure the whole state")
    e_hat = np.full((n, steps, NX), np.nan) if estimating else None
    d_hat = np.full((n, steps), np.nan) if estimating and sensing.gains.disturbance else None
    filt = None
    if estimating:
        from estimator import Estimator

        filt = Estimator(sensing.model, nominal.x, sensing.gains).start(x0 @ C.T + v[:, 0])
    alive = np.arange(n)
    xt = x0.copy()
    clock = time.perf_counter
    for t in range(steps):
        shift = None
        if sensing is None:
            dx = xt - nominal.x[t]
        else:
            y = xt @ C.T + v[alive, t]
            if filt is None:
                dx = y - nominal.x[t]
            else:
                dx, d = filt.correct(t, y)
                e_hat[alive, t] = dx
                if d_hat is not None:
                    d_hat[alive, t] = d
                    shift = d
        t0 = clock()
        if n == 1:
            ut, st = controller(t, dx[0], None if shift is None else shift[0])
        else:
            ut, st = controller(t, dx, shift)
        times[t] = clock() - t0
        u_cmd[alive, t] = ut
        status[alive, t] = st
        if filt is not None:
            filt.predict(t, ut)
        applied = np.atleast_1d(ut) + w[alive, t]
        (xn,) = step(xt, applied)
        e = np.abs(xn - nominal.x[t + 1]).max(axis=1)
        bad = ~(e <= bound[alive])  # NaN counts as bad
        if bad.any():
            diverged_at[alive[bad]] = t + 1
            x[alive[bad], t + 1] = xn[bad]
            keep = ~bad
            alive, xn = alive[keep], xn[keep]
            if filt is not None:
                filt.keep(keep)
            if len(alive) == 0:
                break
        x[alive, t + 1] = xn
        xt = xn
    u = u_cmd + np.where(np.isnan(u_cmd), 0.0, w)
    out = Closed(x, u, times, status, diverged_at, u_cmd, e_hat, d_hat)
    return loop(out, 0) if single else out


def loop(closed, i):
    """Loop ``i`` of a batch ``Closed`` (the controller times are shared)."""
    pick = [None if a is None else a[i] for a in (closed.u_cmd, closed.e_hat, closed.d_hat)]
    return Closed(closed.x[i], closed.u[i], closed.step_time_s, closed.status[i], closed.diverged_at[i], *pick)


def simulate_gains(nominal, K, x0, plant=None, disturbance=None):
    """Closed loop of ``u_t = u_opt_t + K_t (x_t - x_opt_t)`` from ``x0 (4,)``, compiled in one sweep.

    Same result as ``simulate(nominal, GainController(nominal.u, K), x0, ...)``, without the per-step
    Python loop; divergence is marked the same way.
    """
    plant = nominal.params if plant is None else plant
    x0 = np.asarray(x0, dtype=float)
    x, u = dynamics.closed_loop_rollout(x0, nominal.x, nominal.u, K, plant, nominal.dt, nominal.method,
                                        disturbance=disturbance)
    e = np.abs(x - nominal.x).max(axis=1)
    over = np.flatnonzero(~(e <= divergence_bound(e[0])))
    diverged_at = int(over[0]) if len(over) else -1
    if diverged_at >= 0:
        x = x.copy()
        x[diverged_at + 1 :] = np.nan
        u = u.copy()
        u[diverged_at:] = np.nan
    w = 0.0 if disturbance is None else np.asarray(disturbance, dtype=float)
    steps = nominal.steps
    return Closed(x, u + w, np.zeros(steps), np.zeros(steps, dtype=int), np.array(diverged_at), u_cmd=u)


class Metrics(NamedTuple):
    """Tracking quality of one closed loop. Errors are infinity norms over the state [rad, rad/s]."""

    status: str  # one of STATUSES
    max_error: float  # max_t |e_t| (up to the divergence)
    final_error: float  # |e_{N-1}| (inf when diverged)
    last_window_error: float  # max |e_t| over the last settle_window seconds (inf when diverged)
    settling_time: float  # [s] from which |e_t| <= SETTLING_FRACTION max |e|; nan when not settled
    bound_violation: float  # [N m] max(u - u_max, u_min - u, 0) of the commanded torque; nan without bounds
    diverged_at_s: float  # [s] when the loop diverged; nan otherwise
    rms_last_window: float = math.nan  # RMS of |e_t|_2 over the last settle_window seconds
    estimator_rms: float = math.nan  # RMS of |e_hat_t - e_t|_2 over the same window; nan without estimator
    window_s: float = 5.0  # the settle window [s]

    def line(self, bounds_name="violation"):
        """One line of the metrics; what does not apply is said in words."""
        if self.status == "diverged":
            return (f"DIVERGED at t = {self.diverged_at_s:.3f} s (max |e| = {self.max_error:.4g} before it)")
        settling = "not settled" if math.isnan(self.settling_time) else f"settling {self.settling_time:.2f} s"
        text = (f"max |e| {self.max_error:.3g}, final {self.final_error:.1e}, "
                f"last {self.window_s:g} s {self.last_window_error:.1e}")
        text += f", {settling}"
        if not math.isnan(self.bound_violation):
            text += f", {bounds_name} {self.bound_violation:.3g} N m"
        return text

    def noise_line(self):
        """The RMS errors, for runs with noise or an estimator."""
        text = f"RMS |e| over the last {self.window_s:g} s {self.rms_last_window:.2e}"
        if not math.isnan(self.estimator_rms):
            text += f", estimator RMS error {self.estimator_rms:.2e}"
        return text


def error_norms(nominal, closed):
    """``|e_t|_inf`` ``(N,)`` (or ``(n, N)`` for a batch)."""
    return np.abs(closed.x - nominal.x).max(axis=-1)


def metrics(nominal, closed, u_min=None, u_max=None, settle_tol=1e-3, settle_window=5.0):
    """``Metrics`` of one closed loop against the nominal; bounds only for a controller that has them."""
    e = error_norms(nominal, closed)
    t = nominal.t
    diverged_at = int(closed.diverged_at)
    violation = math.nan
    if u_min is not None:
        u = closed.commanded
        u = u[np.isfinite(u)]
        violation = max(0.0, float(np.max(u - u_max, initial=0.0)), float(np.max(u_min - u, initial=0.0)))
    if diverged_at >= 0:
        before = e[:diverged_at]
        return Metrics("diverged", float(before.max()) if len(before) else math.inf, math.inf, math.inf, math.nan,
                       violation, float(t[diverged_at]), window_s=settle_window)
    window = t >= t[-1] - settle_window
    last = float(e[window].max())
    err = closed.x - nominal.x
    rms = float(np.sqrt(np.mean(np.sum(err[window] ** 2, axis=1))))
    est = math.nan
    if closed.e_hat is not None:
        miss = closed.e_hat - err[:-1]
        est = float(np.sqrt(np.mean(np.sum(miss[window[:-1]] ** 2, axis=1))))
    above = np.nonzero(e > SETTLING_FRACTION * e.max())[0]
    status = "settled" if last <= settle_tol else "not_settled"
    if status == "not_settled":
        settling = math.nan
    else:
        settling = 0.0 if len(above) == 0 else float(t[min(above[-1] + 1, len(t) - 1)])
    return Metrics(status, float(e.max()), float(e[-1]), last, settling, violation, math.nan, rms, est, settle_window)


def torque_pulse(nominal, start, duration, amplitude):
    """A torque disturbance ``w (N-1,)``: ``amplitude`` N m on ``[start, start + duration)`` s."""
    t = nominal.t[:-1]
    return np.where((t >= start - 1e-12) & (t < start + duration - 1e-12), amplitude, 0.0)


def trial_perturbations(n, seed=0, high=0.5):
    """``n`` seeded perturbations ``(n, 4)`` from ``U[0, high]^4``."""
    return np.random.default_rng(seed).uniform(0.0, high, (n, NX))


class TrialSummary(NamedTuple):
    """Robustness study of one controller over ``n`` perturbations."""

    name: str
    success_rate: float  # fraction of trials that settled
    worst_error: float  # max over trials of the largest error
    worst_last_window_error: float
    max_bound_violation: float  # [N m]; nan for a controller without bounds
    diverged: int  # trials that diverged
    error_norms: np.ndarray  # (n, N) |e_t| of every trial (NaN after a divergence)
    fallbacks: int  # MPC fallbacks over all trials (0 for TV-LQR)
    qp_steps: int  # MPC steps that needed the QP solver (0 for TV-LQR)
    time_s: float
    rms_last_window: float = math.nan  # the largest RMS error over the last window among trials that did not diverge
    estimator_rms: float = math.nan  # the largest estimator RMS error among them (nan without estimator)
    window_s: float = 5.0  # the settle window [s]

    def line(self):
        violation = "" if math.isnan(self.max_bound_violation) else f", viol. {self.max_bound_violation:.2g}"
        mpc = f", {self.qp_steps} QP" if self.qp_steps else ""
        mpc += f", {self.fallbacks} fallbacks" if self.fallbacks else ""
        return (f"{self.name}: success {100 * self.success_rate:.0f} %, {self.diverged} diverged, "
                f"worst |e| {self.worst_error:.3g}, last {self.window_s:g} s {self.worst_last_window_error:.0e}"
                f"{violation}{mpc}, {self.time_s:.1f} s")


# --------------------------------------------------------------------------
# The runs of Tasks 3 and 4, from a configuration.
# --------------------------------------------------------------------------


class TrackingRun(NamedTuple):
    """Task 3 or 4: the main closed loop from the perturbation, and what it is compared with."""

    task: str  # "task3" or "task4"
    nominal: Nominal
    delta: np.ndarray  # (4,)
    closed: Closed  # the task's controller
    metrics: Metrics
    K: np.ndarray  # (N-1, 1, 4) TV-LQR gains (Task 3's, or Task 4's comparison with the MPC's weights)
    bounds: tuple  # (u_min, u_max) for Task 4, (None, None) for Task 3
    comparison: Closed = None  # Task 4: the unconstrained TV-LQR with the MPC's weights (DARE cost at the end)
    comparison_metrics: Metrics = None
    mpc: object = None  # Task 4: the LTVMPC (its counters)
    wall_time_s: float = 0.0


def _tvlqr_of(lin, settings):
    Q, R, QT = settings.matrices()
    return tvlqr(lin, Q, R, QT)


def mpc_bounds(config, params):
    """Task 4's torque bounds for ``config`` on ``params`` (``InputError`` when ``u_min >= u_max``)."""
    from config import U_BOUNDS_SET1

    return torque_bounds(params, config.mpc.u_min, config.mpc.u_max, U_BOUNDS_SET1)


def build_mpc(config, nominal, lin):
    """Task 4's ``LTVMPC`` along ``nominal`` and the TV-LQR with the same weights, from the DARE solution at
    the end (its fallback and its comparison; with the default terminal weight, the MPC's first move
    wherever no bound is active). Returns ``(mpc, K)``."""
    from ltv_solver_LQR import dare
    from solver_MPC import LTVMPC

    s = config.mpc
    Q, R, QT = s.matrices()
    P_end = dare(lin.A_end, lin.B_end, Q, R)[0]
    lqr = solve_lqr(lin.A, lin.B, Q, R, P_end)
    u_min, u_max = mpc_bounds(config, nominal.params)
    mpc = LTVMPC(lin.A, lin.B, nominal.u, Q, float(R[0, 0]), s.horizon, u_min, u_max, lin.A_end, lin.B_end,
                 lin.u_end, lqr.K, terminal=s.terminal, QT=QT if s.QT is not None else None, solver=s.solver,
                 cost_to_go=lqr.P)
    return mpc, lqr.K


def run_task3(config, nominal, lin=None):
    """Task 3: the TV-LQR with the tracking weights from ``x_opt_0 + delta``. Returns ``TrackingRun``."""
    t0 = time.perf_counter()
    lin = linearize(nominal) if lin is None else lin
    K = _tvlqr_of(lin, config.tracking).K
    delta = config.tracking.delta("task3")
    closed = _gain_loop(nominal, K, nominal.x[0] + delta, plant_of(config, nominal.params),
                          sensing_of(config, nominal, lin))
    s = config.tracking
    m = metrics(nominal, closed, settle_tol=s.settle_tol, settle_window=s.settle_window)
    return TrackingRun("task3", nominal, delta, closed, m, K, (None, None), wall_time_s=time.perf_counter() - t0)


def run_task4(config, nominal, lin=None):
    """Task 4: the MPC from ``x_opt_0 + delta``, and the TV-LQR with the MPC's weights from the same state."""
    t0 = time.perf_counter()
    lin = linearize(nominal) if lin is None else lin
    mpc, K = build_mpc(config, nominal, lin)
    delta = config.tracking.delta("task4")
    x0 = nominal.x[0] + delta
    plant, sensing = plant_of(config, nominal.params), sensing_of(config, nominal, lin)
    closed = simulate(nominal, mpc, x0, plant, sensing=sensing)
    lqr = _gain_loop(nominal, K, x0, plant, sensing)
    s = config.tracking
    m = metrics(nominal, closed, mpc.u_min, mpc.u_max, s.settle_tol, s.settle_window)
    m_lqr = metrics(nominal, lqr, mpc.u_min, mpc.u_max, s.settle_tol, s.settle_window)
    return TrackingRun("task4", nominal, delta, closed, m, K, (mpc.u_min, mpc.u_max), lqr, m_lqr, mpc,
                       time.perf_counter() - t0)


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
                      qp_solves=mpc.steps_qp, x_tvlqr=run.comparison.x, u_tvlqr=run.comparison.u)
    return arrays


# --------------------------------------------------------------------------
# Scenarios and robustness trials of Tasks 3 and 4.
# --------------------------------------------------------------------------


def controllers(config, task, nominal, lin):
    """The controllers of a task's studies, ``[(name, style, simulate(x0, w=None) -> Closed, bounds, mpc)]``,
    each on ``config``'s plant and sensing. Task 3: its TV-LQR. Task 4: the TV-LQR with the MPC's weights
    (unconstrained) and the MPC."""
    plant, sensing = plant_of(config, nominal.params), sensing_of(config, nominal, lin)
    if task == "task3":
        K = _tvlqr_of(lin, config.tracking).K
        return [("TV-LQR", "actual", lambda x0, w=None, ids=None: _gain_loop(nominal, K, x0, plant, sensing, w, ids),
                 (None, None), None)]
    mpc, K = build_mpc(config, nominal, lin)
    bounds = (mpc.u_min, mpc.u_max)
    name = f"MPC ({mpc.terminal})"
    return [("TV-LQR, MPC weights", "tvlqr",
             lambda x0, w=None, ids=None: _gain_loop(nominal, K, x0, plant, sensing, w, ids), (None, None), None),
            (name, "mpc", lambda x0, w=None, ids=None: simulate(nominal, mpc, x0, plant, w, sensing, ids), bounds, mpc)]


def _gain_loop(nominal, K, x0, plant, sensing, w=None, ids=None):
    """The loop of the gains ``K``: compiled when the controller sees the exact state, else stepped with
    ``sensing``; ``x0 (4,)`` gives one ``Closed``, ``x0 (n, 4)`` a batch."""
    x0 = np.asarray(x0, dtype=float)
    if sensing is not None:
        return simulate(nominal, GainController(nominal.u, K), x0, plant, w, sensing, ids)
    if x0.ndim == 1:
        return simulate_gains(nominal, K, x0, plant, w)
    runs = [simulate_gains(nominal, K, x, plant, w) for x in x0]
    return Closed(np.stack([r.x for r in runs]), np.stack([r.u for r in runs]), np.zeros(nominal.steps),
                  np.stack([r.status for r in runs]), np.array([int(r.diverged_at) for r in runs]),
                  np.stack([r.u_cmd for r in runs]))


class Scenario(NamedTuple):
    """One disturbance scenario from ``x_opt_0``: its label, file name and each controller's loop."""

    label: str
    name: str
    runs: list  # [(controller name, style, Closed, Metrics)]


def scenarios(config, nominal, items, log=print):
    """The torque-pulse scenario when ``config`` asks for it: every controller from ``x_opt_0`` (no
    perturbation) on the run's plant, with a torque pulse at the start of the transition."""
    s = config.tracking
    out = []
    if s.pulse:
        start = config.task2.transition[0]
        w = torque_pulse(nominal, start, s.pulse_duration, s.pulse_amplitude)
        label = f"torque pulse {s.pulse_amplitude:+g} N m on [{start:.2f}, {start + s.pulse_duration:.2f}) s"
        runs = []
        for cname, style, sim, bounds, mpc in items:
            if mpc is not None:
                mpc.reset()
            closed = sim(nominal.x[0], w)
            m = metrics(nominal, closed, *bounds, s.settle_tol, s.settle_window)
            log(f" pulse, {cname}:\n   {m.line()}")
            runs.append((cname, style, closed, m))
        out.append(Scenario(label, "scenario_pulse", runs))
    return out


def trials(config, nominal, items, log=print, jobs=None):
    """The robustness study: ``config.tracking.trials`` seeded perturbations for every controller.

    Returns ``[TrialSummary]``. Each controller advances its trials together (the MPC's QP runs only for
    the trials whose window has an active bound), split over ``jobs`` processes (default: the cores);
    a process sends back only the trials' metrics and error norms.
    """
    import workers

    s = config.tracking
    deltas = trial_perturbations(s.trials, s.seed, s.perturbation_high)
    jobs = workers.cores() if jobs is None else jobs
    out = []
    bar = console.Progress(f"{s.trials} trials", len(items)).__enter__()
    for cname, _, sim, bounds, mpc in items:
        t0 = time.perf_counter()

        def part(rows, sim=sim, mpc=mpc, bounds=bounds):
            if mpc is not None:
                mpc.reset()
            closed = sim(nominal.x[0] + deltas[rows], ids=rows)
            ms = [metrics(nominal, loop(closed, i), *bounds, s.settle_tol, s.settle_window) for i in range(len(rows))]
            counters = (mpc.fallbacks, mpc.steps_qp) if mpc is not None else (0, 0)
            return ms, error_norms(nominal, closed), counters

        parts = workers.map_split(part, np.arange(len(deltas)), jobs if len(deltas) >= 8 else 1)
        ms = [m for p in parts for m in p[0]]
        finite = [m.last_window_error for m in ms if m.status != "diverged"]
        summary = TrialSummary(
            name=cname,
            success_rate=float(np.mean([m.status == "settled" for m in ms])),
            worst_error=max(m.max_error for m in ms),
            worst_last_window_error=max(finite) if len(finite) == len(ms) else math.inf,
            max_bound_violation=max((m.bound_violation for m in ms), default=math.nan),
            diverged=sum(m.status == "diverged" for m in ms),
            error_norms=np.concatenate([p[1] for p in parts]),
            fallbacks=sum(p[2][0] for p in parts), qp_steps=sum(p[2][1] for p in parts),
            time_s=time.perf_counter() - t0,
            rms_last_window=_worst(m.rms_last_window for m in ms if m.status != "diverged"),
            estimator_rms=_worst(m.estimator_rms for m in ms if m.status != "diverged"),
            window_s=s.settle_window,
        )
        bar.update()
        log(f" {summary.line()}")
        out.append(summary)
    bar.close()
    return out


def task_studies(config, task, nominal, lin, log=print, jobs=None):
    """The scenarios and the trials that ``config`` asks of Task 3 or 4: ``(scenarios, trial summaries)``."""
    if not (config.tracking.pulse or config.tracking.trials):
        return [], []  # nothing asked: the controllers are not built a second time
    items = controllers(config, task, nominal, lin)
    return scenarios(config, nominal, items, log), (trials(config, nominal, items, log, jobs)
                                                    if config.tracking.trials else [])


def _worst(values):
    """The largest of ``values`` that is not NaN (NaN when there is none)."""
    values = [v for v in values if not math.isnan(v)]
    return max(values) if values else math.nan


def exit_status(m, name, settle_tol=1e-3, settle_window=5.0):
    """The script's exit: 0 when settled or not settled (said in one line), ``NumericalError`` when diverged."""
    if m.status == "diverged":
        raise NumericalError("diverged", f"{name}'s closed loop {m.line()}")
    if m.status == "not_settled":
        print(f"{name}: not settled: largest error over the last {settle_window:g} s {m.last_window_error:.1e} "
              f"> {settle_tol:g} (slow, or an offset)")
    return 0


def available_memory():
    """Bytes of memory available to a new allocation (``MemAvailable``), or ``None`` when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_mpc_size(config, available=None, fraction=0.5):
    """Raise ``InputError`` (flag ``--horizon``) when the condensed QPs would not fit in ``fraction`` of
    the available memory, with the estimate and the largest horizon that fits."""
    from solver_MPC import memory_estimate

    steps = round(config.task2.T / config.dt) - 1
    H = config.mpc.horizon
    available = available_memory() if available is None else available
    if available is None:
        return
    need = memory_estimate(steps, H)
    budget = fraction * available
    if need <= budget:
        return
    fits = 1
    while memory_estimate(steps, fits * 2) <= budget:
        fits *= 2
    lo, hi = fits, fits * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if memory_estimate(steps, mid) <= budget else (lo, mid)
    raise InputError(f"--horizon: the condensed QPs of {steps} windows of H = {H} steps need about "
                     f"{need / 2**30:.1f} GiB, more than half of the {available / 2**30:.1f} GiB available; "
                     f"the largest horizon that fits is H = {lo}")
