"""Closed loops on the non-linear plant (Tasks 3 to 5, the trials and the studies).

``simulate`` runs any controller ``controller(t, dx, shift) -> (u, status)``
(the TV-LQR's ``GainController``, the MPCs) on a batch of initial states at
once, with the real conditions of a ``Sensing`` (noisy or partial
measurements, a Kalman filter, torque noise) and a plant that may differ
from the model. A controller that keeps a state per loop (the NMPC's
previous solutions) has ``keep(mask)``: it is told which loops go on when
some diverge. ``simulate_gains`` is the compiled path of a gain sequence
with the exact state. Errors are ``e_t = x_t - x_opt_t`` and torques are
``u (N-1,)``, ``u[t]`` acting over ``[t_t, t_t+1)``.
"""

import time
from typing import NamedTuple

import numpy as np

import dynamics
from dynamics import NX
from flexlink.loop.metrics import divergence_bound, inf_norms
from flexlink.solvers.estimator import Estimator

ACTIVE_TOL = 1e-9  # [N m] a commanded torque this close to a bound has the bound active


class GainController:
    """``u_t = u_opt_t + K_t dx - shift``, for ``dx (4,)`` or a batch ``(n, 4)``; status always 0.

    ``shift`` is the offset-free filter's estimate of the input disturbance (default 0). With ``bounds =
    (u_min, u_max)`` the commanded torque is saturated to them at each step: the clipped TV-LQR, the
    baseline that shows what the MPC adds where a bound is active.
    """

    def __init__(self, u_nom, K, bounds=None):
        self.u_nom = np.asarray(u_nom, dtype=float)
        self.K = np.asarray(K, dtype=float).reshape(-1, NX)
        self.bounds = None if bounds is None or bounds[0] is None else (float(bounds[0]), float(bounds[1]))

    def __call__(self, t, dx, shift=None):
        if np.ndim(dx) == 1:
            u = float(self.u_nom[t] + self.K[t] @ dx - (0.0 if shift is None else shift))
            return (u if self.bounds is None else min(max(u, self.bounds[0]), self.bounds[1])), 0
        u = self.u_nom[t] + dx @ self.K[t]
        u = u if shift is None else u - shift
        return (u if self.bounds is None else np.clip(u, *self.bounds)), np.zeros(dx.shape[0], dtype=int)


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
    """What the controller sees and what else disturbs the plant (the real conditions).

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


class _Batch:
    """The state of a batch of closed loops while ``simulate`` steps them (the loops still alive)."""

    def __init__(self, nominal, x0, plant, disturbance, sensing, ids, keep=None):
        n, steps = x0.shape[0], nominal.steps
        self.nominal, self.sensing, self.keep = nominal, sensing, keep
        self.step = dynamics.model(nominal.params if plant is None else plant, nominal.dt, nominal.method).sweep(
            "step")
        w = np.zeros((n, steps)) if disturbance is None else np.asarray(disturbance, dtype=float)
        self.w = np.broadcast_to(w, (n, steps))
        self.x = np.full((n, steps + 1, NX), np.nan)
        self.x[:, 0] = x0
        self.u_cmd = np.full((n, steps), np.nan)
        self.status = np.zeros((n, steps), dtype=int)
        self.times = np.zeros(steps)
        self.diverged_at = np.full(n, -1)
        self.bound = np.array([divergence_bound(np.abs(e).max()) for e in x0 - nominal.x[0]])
        self.alive, self.xt = np.arange(n), x0.copy()
        self.rows = slice(None)  # the alive loops as an index: every loop (a view, not a copy) until one diverges
        self.filter = self.e_hat = self.d_hat = None
        if sensing is not None:
            self.v, w_noise = _noises(sensing, np.arange(n) if ids is None else np.asarray(ids), steps)
            self.w = self.w + w_noise
            if sensing.gains is not None:
                self.e_hat = np.full((n, steps, NX), np.nan)
                self.d_hat = np.full((n, steps), np.nan) if sensing.gains.disturbance else None
                self.filter = Estimator(sensing.model, nominal.x, sensing.gains).start(
                    x0 @ sensing.C.T + self.v[:, 0])

    def measure(self, t):
        """What the controller sees at step ``t``: the (estimated) error and the disturbance shift."""
        if self.sensing is None:
            return self.xt - self.nominal.x[t], None
        y = self.xt @ self.sensing.C.T + self.v[self.rows, t]
        if self.filter is None:
            return y - self.nominal.x[t], None
        dx, d = self.filter.correct(t, y)
        self.e_hat[self.rows, t] = dx
        if self.d_hat is None:
            return dx, None
        self.d_hat[self.rows, t] = d
        return dx, d

    def advance(self, t, ut):
        """Apply the commanded ``ut`` at step ``t``; returns whether any loop is still alive."""
        alive, rows = self.alive, self.rows
        if self.filter is not None:
            self.filter.predict(t, ut)
        (xn,) = self.step(self.xt, np.atleast_1d(ut) + self.w[rows, t])
        e = inf_norms(xn - self.nominal.x[t + 1])
        bad = ~(e <= self.bound[rows])  # NaN counts as bad
        if bad.any():
            self.diverged_at[alive[bad]] = t + 1
            self.x[alive[bad], t + 1] = xn[bad]
            keep = ~bad
            alive, xn = alive[keep], xn[keep]
            if self.filter is not None:
                self.filter.keep(keep)
            if self.keep is not None:
                self.keep(keep)
            self.alive = self.rows = alive
        self.x[self.rows, t + 1] = xn
        self.xt = xn
        return len(alive) > 0

    def closed(self):
        u = self.u_cmd + np.where(np.isnan(self.u_cmd), 0.0, self.w)
        return Closed(self.x, u, self.times, self.status, self.diverged_at, self.u_cmd, self.e_hat, self.d_hat)


def simulate(nominal, controller, x0, plant=None, disturbance=None, sensing=None, ids=None):
    """Closed loops of ``controller(t, dx, shift) -> (u, status)`` on the non-linear plant.

    ``x0 (4,)`` or ``(n, 4)``; ``plant`` the plant's ``Params`` (default the
    nominal's); ``disturbance`` ``w (N-1,)`` or ``(n, N-1)`` a torque the plant
    adds; ``sensing`` a ``Sensing`` (default: the controller sees the exact
    state; without a filter it must measure the whole state). The controller
    gets the (estimated) error and, with the offset-free filter, the estimated
    input disturbance as ``shift``. ``ids (n,)`` numbers the loops for their
    noise seeds (default ``0 .. n-1``). A loop whose error passes
    ``divergence_bound`` stops there (its later states are NaN).
    Returns ``Closed`` with the shapes of ``x0``.
    """
    single = np.ndim(x0) == 1
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    batch = _Batch(nominal, x0, plant, disturbance, sensing, ids, getattr(controller, "keep", None))
    one = x0.shape[0] == 1
    clock = time.perf_counter
    for t in range(nominal.steps):
        dx, shift = batch.measure(t)
        t0 = clock()
        if one:
            ut, st = controller(t, dx[0], None if shift is None else shift[0])
        else:
            ut, st = controller(t, dx, shift)
        batch.times[t] = clock() - t0
        batch.u_cmd[batch.rows, t] = ut
        batch.status[batch.rows, t] = st
        if not batch.advance(t, ut):
            break
    closed = batch.closed()
    return loop(closed, 0) if single else closed


def simulate_bank(nominal, controllers, x0, plant=None, disturbance=None):
    """The closed loops of several controllers stepped together on one plant, with the exact state: loop
    ``i`` runs ``controllers[i]`` from ``x0[i]`` (``x0 (n, 4)``; ``disturbance`` ``(N-1,)`` or ``(n, N-1)``).

    Each controller is called as ``simulate`` calls the controller of a single loop, and the plant steps
    every loop in one call, so loop ``i`` has the numbers of ``simulate(nominal, controllers[i], x0[i],
    plant, disturbance)`` with a fraction of its Python work per step. Returns one ``Closed`` per loop,
    each with the times of its own controller.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    n = x0.shape[0]
    if len(controllers) != n:
        raise ValueError(f"{len(controllers)} controllers for {n} loops")
    batch = _Batch(nominal, x0, plant, disturbance, None, None)
    times = np.zeros((n, nominal.steps))
    clock = time.perf_counter
    for t in range(nominal.steps):
        dx, _ = batch.measure(t)
        alive = batch.alive
        ut, st = np.empty(len(alive)), np.empty(len(alive), dtype=int)
        for j, i in enumerate(alive):
            t0 = clock()
            ut[j], st[j] = controllers[i](t, dx[j], None)
            times[i, t] = clock() - t0
        batch.u_cmd[batch.rows, t] = ut
        batch.status[batch.rows, t] = st
        if not batch.advance(t, ut):
            break
    closed = batch.closed()
    return [loop(closed, i)._replace(step_time_s=times[i]) for i in range(n)]


def closed_from(nominal, x, u, u_cmd=None, e_hat=None):
    """The ``Closed`` of a loop from its saved states ``x (N, 4)``, torque ``u``, commanded torque ``u_cmd``
    (default ``u``) and estimated errors ``e_hat``: where it diverged is found as the loop marked it, at the
    first error past ``divergence_bound``; the controller's times and statuses, not saved, are zeros."""
    e = inf_norms(x - nominal.x)
    over = np.flatnonzero(~(e <= divergence_bound(e[0])))
    steps = nominal.steps
    return Closed(x, u, np.zeros(steps), np.zeros(steps, dtype=int), np.array(int(over[0]) if len(over) else -1),
                  u_cmd=u if u_cmd is None else u_cmd, e_hat=e_hat)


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
    e = inf_norms(x - nominal.x)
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


def gain_loop(nominal, K, x0, plant=None, sensing=None, w=None, ids=None, bounds=None):
    """The loop of the gains ``K``: compiled when the controller sees the exact state and has no ``bounds``,
    else stepped (``sensing``; ``bounds`` saturate the commanded torque, see ``GainController``);
    ``x0 (4,)`` gives one ``Closed``, ``x0 (n, 4)`` a batch."""
    x0 = np.asarray(x0, dtype=float)
    if sensing is not None or (bounds is not None and bounds[0] is not None):
        return simulate(nominal, GainController(nominal.u, K, bounds), x0, plant, w, sensing, ids)
    if x0.ndim == 1:
        return simulate_gains(nominal, K, x0, plant, w)
    runs = [simulate_gains(nominal, K, x, plant, w) for x in x0]
    return Closed(np.stack([r.x for r in runs]), np.stack([r.u for r in runs]), np.zeros(nominal.steps),
                  np.stack([r.status for r in runs]), np.array([int(r.diverged_at) for r in runs]),
                  np.stack([r.u_cmd for r in runs]))


def torque_pulse(nominal, start, duration, amplitude):
    """A torque disturbance ``w (N-1,)``: ``amplitude`` N m on ``[start, start + duration)`` s."""
    t = nominal.t[:-1]
    return np.where((t >= start - 1e-12) & (t < start + duration - 1e-12), amplitude, 0.0)


def trial_perturbations(n, seed, high):
    """``n`` seeded perturbations ``(n, 4)`` from ``U[0, high]^4``."""
    return np.random.default_rng(seed).uniform(0.0, high, (n, NX))
