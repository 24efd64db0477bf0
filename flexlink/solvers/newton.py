"""Newton's method for optimal control in closed-loop form (Tasks 1 and 2).

Problem: minimize the tracking cost ``J(x, u)`` of ``cost.TrackingCost``
subject to ``x_{t+1} = f(x_t, u_t)``, ``x_0`` given (see ``docs/model.md``).

One iteration at the feasible trajectory ``(x^k, u^k)``, ``N`` samples:

1. Backward sweep: the Jacobians ``A_t, B_t`` along the trajectory, the cost
   gradients ``q_t = Q (x_t - xr_t)``, ``r_t = R (u_t - ur_t)``,
   ``qT = QT (x_{N-1} - xr_{N-1})``, and the affine LQR of the descent
   direction by the Riccati recursion: gains ``K_t`` and feed-forward
   ``sigma_t``. Its weights are the cost's Hessians ``Q, R, QT``
   (Gauss-Newton, the default) or, with ``hessian="exact"``, the Hessian of
   the Lagrangian ``[[Q, 0], [0, R]] + alpha sum lambda_{t+1}' d2f_t``.
   The same sweep gives the slope of the cost along the closed-loop update,
   ``dJ = sum_t (r_t + B_t' mu_{t+1}) sigma_t`` with the closed-loop costates
   ``mu_t = q_t + K_t' r_t + (A_t + B_t K_t)' mu_{t+1}``, ``mu_{N-1} = qT``:
   the same number as ``sum_t (q_t' dx_t + r_t du_t) + qT' dx_{N-1}`` along
   the linearized closed loop ``dx_0 = 0``, ``du_t = sigma_t + K_t dx_t``,
   ``dx_{t+1} = A_t dx_t + B_t du_t``.
2. The first rollout of the line search also propagates that linearized
   closed loop, for the direction ``du`` and its norm ``||du||_2``.
3. Armijo line search on the closed-loop rollout of the non-linear model,
   ``u_t = u_t^k + gamma sigma_t + K_t (x_t - x_t^k)``: from ``gamma0 = 1``,
   multiply by ``beta`` until ``J(gamma) <= J + c gamma dJ`` (relaxed by
   ``ROUNDING_SLACK |J|`` for rounding, see there).

Why this slope. The textbook slope ``sum_t (r_t + B_t' lambda_{t+1}) du_t``
with the open-loop costates ``lambda_t = q_t + A_t' lambda_{t+1}`` is the same
number in exact arithmetic, but those costates grow like the open-loop
dynamics backward in time: an iterate that overshoots the goal has a truly
unstable mode (about +0.7 1/s on Set 1, grown from the neutral direction of
eq2), and on Sets 2 and 3 Forward Euler also pushes the lightly damped
elastic mode just outside the unit circle. Over long horizons they reach
1e26 and the sum cancels to noise (``dJ = -2e10`` for a true slope of
``-6e4`` at T = 200 s).
The closed-loop costates above are propagated by the stabilized closed loop,
so their accuracy does not depend on the horizon.

The exact Hessian needs costates too. It uses the closed-loop costates
``lambda_t = q_t + K_t' r_t + (A_t + B_t K_t)' lambda_{t+1}``,
``lambda_{N-1} = qT``, with the Gauss-Newton gains ``K_t`` of the same
iterate (computed in the same sweep). At a stationary point
``r_t + B_t' lambda_{t+1} = 0`` and they equal the open-loop costates, so the
method keeps Newton's quadratic convergence, while away from it they stay
bounded. Where the Riccati recursion with ``alpha = 1`` is not well posed
(some ``R + B' P B < reg``), ``alpha`` is halved up to ``ALPHA_TRIALS``
times and then set to 0 (the Gauss-Newton step) for that iteration.

Every sweep is one compiled kernel (``fastcall.Sweep``) reading the
trajectory, the references and the weights from preallocated buffers; one
iteration is a few kernel calls. The kernels and buffers of a model and size
belong to a ``Workspace``; building it (compiling, or loading the compiled
kernels) is timed apart from the solve.

It stops when ``||du||_2 <= tol`` (``converged``), after ``max_iter`` steps
(``max_iter``), when Armijo fails in ``max_backtracks`` trials
(``line_search_failed``), or on NaN or Inf (``diverged``). In every case the
result holds the best (last accepted) iterate and the whole history.
"""

import dataclasses
import math
import time
from typing import NamedTuple

import numpy as np

from dynamics import NX, Model
from flexlink.base.errors import InputError
from flexlink.solvers import newton_kernels

STATUSES = ("converged", "max_iter", "line_search_failed", "diverged")
HESSIANS = ("gauss-newton", "exact")
TOL = 1e-6  # stop when ||du||_2 <= TOL [N m]
MAX_ITER = 50  # Newton steps at most (Gauss-Newton needs 20 on the report's 10 s comparison)
ALPHA_TRIALS = 5  # halvings of the second-order term before the exact Hessian falls back to Gauss-Newton
# Rounding in a closed-loop rollout moves J by about 1e-15 |J| (each state is
# rounded at every step and weighed by the cost gradient). As IPOPT does
# (Waechter and Biegler 2006, section 3.9), the Armijo test is relaxed by
# ROUNDING_SLACK |J|, so that near the optimum the full step is not rejected
# for noise alone; ||du|| then falls to about 1e-13 instead of stalling near 1e-6.
ROUNDING_SLACK = 1e-14


@dataclasses.dataclass(frozen=True)
class Armijo:
    """Armijo backtracking parameters."""

    gamma0: float = 1.0
    beta: float = 0.7
    c: float = 0.5
    max_backtracks: int = 20

    def __post_init__(self):
        if not 0 < self.gamma0 <= 1:
            raise InputError(f"Armijo.gamma0 must be in (0, 1], got {self.gamma0!r}")
        if not 0 < self.beta < 1:
            raise InputError(f"Armijo.beta must be in (0, 1), got {self.beta!r}")
        if not 0 < self.c < 1:
            raise InputError(f"Armijo.c must be in (0, 1), got {self.c!r}")
        if int(self.max_backtracks) != self.max_backtracks or self.max_backtracks < 0:
            raise InputError(f"Armijo.max_backtracks must be a non-negative integer, got {self.max_backtracks!r}")


class Rollout(NamedTuple):
    """A closed-loop update of the trajectory (``Workspace.rollout``)."""

    x: np.ndarray  # (N, 4)
    u: np.ndarray  # (N-1,)
    J: float  # its cost; inf when the rollout blows up
    decrease: float  # J - J_old, by the accurate difference; inf when the rollout blows up
    du: np.ndarray = None  # (N-1,) the direction's input of the linearized closed loop (direction=True only)


@dataclasses.dataclass
class Direction:
    """The descent direction of one iteration (what a line-search plot needs)."""

    K: np.ndarray  # (N-1, 1, 4) gains
    sigma: np.ndarray  # (N-1,) feed-forward
    du: np.ndarray  # (N-1,) input direction of the linearized closed loop
    dJ: float  # slope of J along the closed-loop update


@dataclasses.dataclass
class NewtonResult:
    """Outcome of ``solve``. Histories are indexed by iteration ``k = 0, 1, ...``."""

    x: np.ndarray  # (N, 4) best trajectory
    u: np.ndarray  # (N-1,) its inputs
    status: str  # one of STATUSES
    message: str
    iterations: int  # accepted Newton steps
    cost_history: np.ndarray  # (iterations + 1,) J at each iterate
    descent_norm_history: np.ndarray  # ||du||_2 at each iterate where it was computed
    dJ_history: np.ndarray  # dJ at each iterate where it was computed
    step_sizes: np.ndarray  # (iterations,) accepted gamma
    armijo_trials: list  # per line search: array (n_trials, 2) of (gamma, J(gamma))
    x_history: list  # iterates x^k, (N, 4) each
    u_history: list  # iterates u^k, (N-1,) each
    directions: list  # Direction at each iterate where it was computed
    hessian_scale: np.ndarray  # exact Hessian only: the alpha of each direction (1 = exact, 0 = Gauss-Newton)
    solve_time_s: float  # the iterations, without building the workspace
    setup_time_s: float  # building the workspace: compiling its kernels or loading them
    hessian: str

    @property
    def converged(self):
        return self.status == "converged"

    @property
    def cost(self):
        return float(self.cost_history[-1])


class Workspace:
    """The compiled sweeps and buffers of Newton's method for one model, horizon and Hessian.

    ``Workspace(model, N, hessian)`` compiles (or loads) the sweeps of ``newton_kernels``: the fused C
    loops, or the chunked CasADi kernels where they cannot be compiled; ``solve`` builds one when it is
    given none. Reusing a workspace for several solves of the same size saves that time; its buffers are
    overwritten by each (the results own their arrays).
    """

    def __init__(self, model, N, hessian=HESSIANS[0]):
        if hessian not in HESSIANS:
            raise InputError(f"hessian must be one of {HESSIANS}, got {hessian!r}")
        t0 = time.perf_counter()
        self.model, self.N, self.hessian = model, int(N), hessian
        fused = newton_kernels.Fused(model, self.N, hessian)
        self.sweeps = fused if fused.available else newton_kernels.Chunked(model, self.N, hessian)
        self.zeros = dict(x=np.zeros((self.N, NX)), K=np.zeros((self.N - 1, NX)), sigma=np.zeros(self.N - 1))
        self.setup_time_s = time.perf_counter() - t0

    def bind(self, cost):
        """Write the cost's references and weights into the buffers (once per solve)."""
        if cost.N != self.N:
            raise InputError(f"cost has {cost.N} samples, the workspace {self.N}")
        self.cost = cost
        self.sweeps.bind(cost)
        self._carry = newton_kernels.end_carry(cost.QT, np.zeros(NX), self.hessian == "exact")

    def backward_into(self, x, u, alpha, K, sigma, keep=False):
        """The backward sweep at ``(x, u)`` into ``K (N-1, 4)``, ``sigma (N-1,)``: returns ``(dJ, min Huu)``.
        ``keep`` keeps its Jacobians for the next ``rollout_into(..., kept=True)`` at the same ``(x, u)``.
        Arrays are C-contiguous floats of these shapes (``backward_sweep`` checks them)."""
        cost = self.cost
        qT = cost.QT @ (x[-1] - cost.x_ref[-1])
        carry = newton_kernels.end_carry(cost.QT, qT, self.hessian == "exact", out=self._carry)
        return self.sweeps.backward(carry, x, u, alpha, K, sigma, keep)

    def rollout_into(self, x, u, K, sigma, gamma, x_new, u_new, du=None, kept=False):
        """The closed-loop update of ``(x, u)`` with step ``gamma`` into ``x_new (N, 4)``, ``u_new (N-1,)``
        (and, with ``du (N-1,)``, the direction's input): returns ``(J, J - J_old)``, both inf when the
        rollout blows up. Arrays are C-contiguous floats of these shapes (``rollout`` checks them)."""
        cost = self.cost
        cost_sum, diff_sum = self.sweeps.rollout(x, u, K, sigma, gamma, x_new, u_new, du, kept)
        with np.errstate(all="ignore"):
            e_end = x_new[-1] - cost.x_ref[-1]
            total = float(cost_sum + 0.5 * e_end @ cost.QT @ e_end)
            ddx = x_new[-1] - x[-1]
            diff = float(diff_sum + 0.5 * ddx @ cost.QT @ (x_new[-1] + x[-1] - 2 * cost.x_ref[-1]))
        if not (math.isfinite(total) and math.isfinite(diff)):
            return math.inf, math.inf
        return total, diff

    def _inputs(self, **arrays):
        """The arrays as C-contiguous floats, each checked against its shape."""
        steps = self.N - 1
        shapes = dict(x=(self.N, NX), u=(steps,), K=(steps, NX), sigma=(steps,))
        out = []
        for name, a in arrays.items():
            a = np.ascontiguousarray(a, dtype=float)
            if a.shape != shapes[name]:
                raise InputError(f"{name} must have shape {shapes[name]}, got {a.shape}")
            out.append(a)
        return out

    def rollout(self, x, u, K, sigma, gamma, direction=False):
        """The closed-loop update of ``(x, u)`` with step ``gamma`` on the model: a ``Rollout``.

        ``K (N-1, 4)`` and ``sigma (N-1,)`` as ``backward_sweep`` returns them; with ``direction`` the
        rollout also propagates the direction's linearized closed loop, for its ``du``.
        """
        x, u, K, sigma = self._inputs(x=x, u=u, K=K, sigma=sigma)
        x_new, u_new = np.empty_like(x), np.empty_like(u)
        du = np.empty_like(u) if direction else None
        J, decrease = self.rollout_into(x, u, K, sigma, float(gamma), x_new, u_new, du)
        return Rollout(x_new, u_new, J, decrease, du)

    def backward_sweep(self, x, u, alpha=1.0):
        """The backward sweep at ``(x, u)``: ``(K (N-1, 4), sigma (N-1,), dJ, min Huu)``, fresh arrays."""
        x, u = self._inputs(x=x, u=u)
        K, sigma = np.empty((self.N - 1, NX)), np.empty(self.N - 1)
        dJ, min_huu = self.backward_into(x, u, float(alpha), K, sigma)
        return K, sigma, dJ, min_huu


def default_armijo(hessian):
    """The line-search parameters used when ``solve`` is given none.

    Gauss-Newton uses ``c = 0.5`` (the report's value). For the exact
    Hessian the full step satisfies ``J(1) = J + dJ / 2 + O(|du|^3)``: with
    ``c = 1/2`` it sits on the Armijo boundary to second order, and
    third-order terms decide whether the quadratic tail appears. Any
    ``c < 1/2`` accepts the full step near the optimum (Nocedal and Wright,
    Theorem 3.6), so the exact Hessian uses ``c = 0.25``.
    """
    return Armijo() if hessian == "gauss-newton" else Armijo(c=0.25)


def _check_solve_args(model, cost, x0, u_init, tol, max_iter):
    if not isinstance(model, Model):
        raise InputError(f"model must be a dynamics.Model, got {type(model).__name__}")
    if isinstance(tol, bool) or not (isinstance(tol, (int, float)) and np.isfinite(tol) and tol > 0):
        raise InputError(f"tol must be a positive number, got {tol!r}")
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or max_iter < 0:
        raise InputError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (NX,) or not np.all(np.isfinite(x0)):
        raise InputError(f"x0 must be a finite array of shape (4,), got {x0!r}")
    u = np.asarray(u_init, dtype=float).reshape(-1)
    if u.shape != (cost.N - 1,) or not np.all(np.isfinite(u)):
        raise InputError(f"u_init must be a finite array of shape ({cost.N - 1},), got shape {u.shape}")
    return x0, u.copy()


def _direction(ws, x, u, reg, alphas, K, sigma):
    """The backward sweep of one iteration into ``K``, ``sigma`` (its Jacobians kept for the first rollout);
    with the exact Hessian, ``alpha`` is halved until it is well posed (each iteration's ``alpha`` is
    appended to ``alphas``). Returns ``(dJ, min Huu)``."""
    if ws.hessian == "gauss-newton":
        return ws.backward_into(x, u, 1.0, K, sigma, keep=True)
    alpha = 1.0
    for _ in range(ALPHA_TRIALS):
        dJ, min_huu = ws.backward_into(x, u, alpha, K, sigma, keep=True)
        if min_huu >= reg:
            break
        alpha /= 2
    else:
        alpha = 0.0
        dJ, min_huu = ws.backward_into(x, u, alpha, K, sigma, keep=True)
    alphas.append(alpha)
    return dJ, min_huu


def armijo_accepts(decrease, gamma, dJ, J, c):
    """The Armijo test ``J(gamma) - J <= c gamma dJ``, relaxed by ``ROUNDING_SLACK |J|`` for rounding."""
    return decrease <= c * gamma * dJ + ROUNDING_SLACK * abs(J)


def _line_search(ws, armijo, x, u, J, K, sigma, dJ, first, trial):
    """Armijo backtracking from ``first = (J, decrease)`` at ``gamma0`` (the rollout with the direction,
    already in ``trial``); the later trials are rolled out into ``trial = (x, u)``, which ends holding the
    accepted one. Returns ``(accepted gamma or None, trials (n, 2), its J or None)``."""
    gamma = armijo.gamma0
    trials = []
    for i in range(armijo.max_backtracks + 1):
        J_new, decrease = first if i == 0 else ws.rollout_into(x, u, K, sigma, gamma, *trial)
        trials.append((gamma, J + decrease))
        if armijo_accepts(decrease, gamma, dJ, J, armijo.c):
            return gamma, np.array(trials), J_new
        gamma *= armijo.beta
    return None, np.array(trials), None


class _Slots:
    """Arrays of several shapes, taken one at a time from blocks allocated for all of them at once: a solve's
    iterates and directions are a few allocations instead of five per iteration. A block holds at most
    ``count`` of each and stays below 4 MiB: numpy asks the system for huge pages from there on, whose
    zeroing and compaction cost a solve more than they save (measured: 9 ms of system time against 2)."""

    BLOCK_BYTES = 4 * 1024 * 1024 - 4096

    def __init__(self, shapes, count):
        self.shapes = shapes
        self.sizes = {name: int(np.prod(shape)) for name, shape in shapes.items()}
        self.count = max(1, min(count, self.BLOCK_BYTES // (8 * sum(self.sizes.values()))))
        self.free = {name: [] for name in shapes}

    def take(self, name):
        if not self.free[name]:
            self._grow()
        return self.free[name].pop()

    def _grow(self):
        n = self.count
        block = np.empty(n * sum(self.sizes.values()))
        start = 0
        for name, shape in self.shapes.items():
            views = block[start : start + n * self.sizes[name]].reshape((n,) + shape)
            self.free[name] = list(views[::-1]) + self.free[name]  # taken from the end: in order, the old first
            start += n * self.sizes[name]


class _History:
    """What ``solve`` records at each iterate, in preallocated slots, and the ``NewtonResult`` made of it.

    The iterates ``x^k, u^k`` and the directions ``K, sigma, du`` of a solve live in blocks of slots
    (``_Slots``); a line search rolls its trials out into the next iterate's slots, ``trial``.
    """

    def __init__(self, N, max_iter):
        shapes = dict(x=(N, NX), u=(N - 1,), K=(N - 1, NX), sigma=(N - 1,), du=(N - 1,))
        self._slots = _Slots(shapes, max_iter + 2)
        self.trial = (self._slots.take("x"), self._slots.take("u"))
        self.costs, self.norms, self.slopes, self.gammas, self.trials = [], [], [], [], []
        self.xs, self.us, self.directions, self.alphas = [], [], [], []

    def direction(self):
        """Fresh ``K (N-1, 4), sigma, du`` slots for the direction at the current iterate."""
        return self._slots.take("K"), self._slots.take("sigma"), self._slots.take("du")

    def accept(self, gamma, J):
        """The trajectory in ``trial``, of cost ``J``, is the next iterate (``gamma`` None: the first)."""
        self.x, self.u = self.trial
        self.J = J
        self.costs.append(J)
        if gamma is not None:
            self.gammas.append(gamma)
        self.xs.append(self.x)
        self.us.append(self.u)
        self.trial = (self._slots.take("x"), self._slots.take("u"))

    def result(self, status, message, k, ws, t_start):
        return NewtonResult(
            x=self.x, u=self.u, status=status, message=message, iterations=k, cost_history=np.array(self.costs),
            descent_norm_history=np.array(self.norms), dJ_history=np.array(self.slopes),
            step_sizes=np.array(self.gammas), armijo_trials=self.trials, x_history=self.xs, u_history=self.us,
            directions=self.directions, hessian_scale=np.array(self.alphas),
            solve_time_s=time.perf_counter() - t_start, setup_time_s=ws.setup_time_s, hessian=ws.hessian)


def _iterate(ws, armijo, tol, max_iter, reg, hist, log, t_start):
    """Newton's iterations from ``hist``'s start until a status; returns ``(status, message, iterations)``."""
    k = 0
    while True:
        x, u, J = hist.x, hist.u, hist.J
        K, sigma, du = hist.direction()
        dJ, min_huu = _direction(ws, x, u, reg, hist.alphas, K, sigma)
        # the rollout at gamma0 also propagates the direction's linearized closed loop: du and its norm
        first = ws.rollout_into(x, u, K, sigma, armijo.gamma0, *hist.trial, du, kept=True)
        norm = float(np.linalg.norm(du))
        hist.norms.append(norm)
        hist.slopes.append(dJ)
        hist.directions.append(Direction(K=K[:, None, :], sigma=sigma, du=du, dJ=dJ))
        if not (min_huu > 0 and np.isfinite(dJ) and np.isfinite(norm)):
            return "diverged", f"no finite descent direction at iteration {k} (min R + B'PB = {min_huu:.3e})", k
        if norm <= tol:
            return "converged", f"||du|| {norm:.2e} <= tol {tol:.1e} after {k} iterations", k
        if k == max_iter:
            return "max_iter", f"||du|| {norm:.2e} > tol {tol:.1e} after {k} iterations", k
        gamma, trials, J_new = _line_search(ws, armijo, x, u, J, K, sigma, dJ, first, hist.trial)
        hist.trials.append(trials)
        if log is not None:
            step = "no step" if gamma is None else f"gamma {gamma:.4f}"
            log(f"iteration {k:2d}: J = {J:.10e}  ||du|| {norm:.2e}  dJ {dJ:.2e}  {step} "
                f"({len(trials)} trial{'s' if len(trials) > 1 else ''})  {time.perf_counter() - t_start:.3f} s")
        if gamma is None:
            return "line_search_failed", f"Armijo found no step in {len(trials)} trials at iteration {k} " \
                                         f"(dJ = {dJ:.3e})", k
        hist.accept(gamma, J_new)
        k += 1


def solve(model, cost, x0, u_init, tol=TOL, max_iter=MAX_ITER, hessian=HESSIANS[0], armijo=None, reg=1e-8,
          log=None, workspace=None):
    """Newton's method in closed-loop form for the tracking problem ``cost`` on ``model``.

    Parameters
    ----------
    model : dynamics.Model
        The discrete model (parameters, ``dt`` and method).
    cost : cost.TrackingCost
        Weights and references over ``N`` samples.
    x0 : (4,) initial state.
    u_init : (N-1,) initial inputs; the initial trajectory is their rollout,
        so every iterate is feasible.
    tol : stop when ``||du||_2 <= tol``.
    max_iter : at most this many Newton steps.
    hessian : ``"gauss-newton"`` or ``"exact"``.
    armijo : line-search parameters; default ``default_armijo(hessian)``.
    reg : smallest ``R + B' P B`` accepted with the exact Hessian.
    log : optional callable taking one line per iteration.
    workspace : a ``Workspace`` of this model, size and Hessian to reuse.

    Returns
    -------
    NewtonResult
    """
    x0, u = _check_solve_args(model, cost, x0, u_init, tol, max_iter)
    if workspace is None:
        workspace = Workspace(model, cost.N, hessian)  # it checks the Hessian's name
    elif (workspace.model, workspace.N, workspace.hessian) != (model, cost.N, hessian):
        raise InputError("workspace was built for another model, size or Hessian")
    ws = workspace
    armijo = default_armijo(hessian) if armijo is None else armijo
    t_start = time.perf_counter()
    ws.bind(cost)
    x = ws.zeros["x"].copy()
    x[0] = x0
    hist = _History(cost.N, max_iter)
    J, _ = ws.rollout_into(x, u, ws.zeros["K"], ws.zeros["sigma"], 0.0, *hist.trial)  # the rollout of u_init
    hist.accept(None, J)
    if np.isfinite(hist.J):
        status, message, k = _iterate(ws, armijo, tol, max_iter, reg, hist, log, t_start)
    else:
        status, k = "diverged", 0
        message = ("the rollout of u_init is not finite" if not np.isfinite(hist.x).all() else
                   f"the cost of u_init's rollout overflows (J = {hist.J:g}): the weights are too large for its errors")
    result = hist.result(status, message, k, ws, t_start)
    if log is not None:
        log(f"iteration {k:2d}: J = {result.cost:.10e}  {status}: {message}")
    return result


def descent_norm(model, cost, x, u, hessian=HESSIANS[0], reg=1e-8):
    """``||du||_2`` of Newton's direction at the trajectory ``x (N, 4)``, ``u (N-1,)``: one backward sweep
    and the direction's linearized closed loop, what ``solve`` compares with its tolerance. A stored
    optimum is stationary when this is at most the tolerance it was solved to."""
    ws = Workspace(model, cost.N, hessian)
    ws.bind(cost)
    x, u = ws._inputs(x=x, u=u)
    K, sigma = np.empty((ws.N - 1, NX)), np.empty(ws.N - 1)
    _direction(ws, x, u, reg, [], K, sigma)
    return float(np.linalg.norm(ws.rollout(x, u, K, sigma, 1.0, direction=True).du))


def line_search_profile(result, iteration, model, cost, gammas, workspace=None):
    """True cost ``J(gamma)`` of the closed-loop update of ``iteration`` on the grid ``gammas``.

    Returns ``J (len(gammas),)``, as ``J^k + (J(gamma) - J^k)`` with the accurate difference; what
    the Armijo plots draw.
    """
    ws = Workspace(model, cost.N, result.hessian) if workspace is None else workspace
    ws.bind(cost)
    d = result.directions[iteration]
    x, u = result.x_history[iteration], result.u_history[iteration]
    J = result.cost_history[iteration]
    return np.array([J + ws.rollout(x, u, d.K[:, 0, :], d.sigma, g).decrease for g in gammas])
