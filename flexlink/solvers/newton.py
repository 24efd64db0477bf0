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
import functools
import time
from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import NU, NX, Model
from flexlink.base.errors import InputError
from flexlink.base.fastcall import CHUNKS, Sweep, mat
from ltv_solver_LQR import riccati_stage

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
NW = NX * NX + 1  # the weights of a stage, Q row-major and R, as one kernel input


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


# --------------------------------------------------------------------------
# Kernels: one stage of each sweep, as CasADi functions of the model.
# --------------------------------------------------------------------------


def _stage_cost_terms(x, u, xr, ur, w):
    Q, R = mat(w[: NX * NX], NX, NX), w[NX * NX]
    return Q, R, Q @ (x - xr), R * (u - ur)


_UPPER = [(i, j) for i in range(NX) for j in range(i, NX)]  # the 10 entries of a symmetric 4 x 4 matrix
NP = len(_UPPER)


def _symmetric(v):
    """The symmetric ``(4, 4)`` SX matrix of its upper triangle ``v (10,)`` (row by row)."""
    M = ca.SX(NX, NX)
    for k, (i, j) in enumerate(_UPPER):
        M[i, j] = v[k]
        M[j, i] = v[k]
    return M


def _upper(M):
    return ca.vertcat(*[M[i, j] for i, j in _UPPER])


def upper_triangle(P):
    """The upper triangle ``(10,)`` of a symmetric numpy ``(4, 4)``, as the kernels carry it."""
    return np.array([P[i, j] for i, j in _UPPER])


def _riccati(A, B, Wxx, Wuu, Wux, q, r, P, p, lam):
    """One backward step of the affine LQR (``ltv_solver_LQR.riccati_stage``, no drift), and the
    closed-loop costate.

    Returns ``K, sigma, Huu, P_t, p_t``, the costate ``lambda_t = q + K' r + (A + B K)' lambda_{t+1}``
    and this stage's term ``(r + B' lambda_{t+1}) sigma`` of the slope ``dJ`` along the closed-loop update.
    ``P_t`` is symmetric; only its upper triangle is carried.
    """
    K, sigma, Huu, P_new, p_new = riccati_stage(P, p, A, B, Wxx, Wuu, Wux, q, r, ca.SX(NX, 1))
    lam_new = q + K.T @ r + (A + B @ K).T @ lam
    slope = (r + B.T @ lam) * sigma
    return K, sigma, Huu, P_new, p_new, lam_new, slope


def _backward_kernel(model, exact):
    """Backward stage ``t``: the carried ``(P, p, lambda)`` at ``t+1`` to ``t`` (with the exact Hessian,
    the Gauss-Newton triple, whose costate weights the second-order term, and the exact one);
    per stage ``K (4), sigma, Huu`` and the stage's term of ``dJ``."""
    x, u, xr, ur = ca.SX.sym("x", NX), ca.SX.sym("u"), ca.SX.sym("xr", NX), ca.SX.sym("ur")
    w, alpha = ca.SX.sym("w", NW), ca.SX.sym("alpha")
    A_flat, B = model.jac(x, u)
    A = mat(A_flat, NX, NX)
    Q, R, q, r = _stage_cost_terms(x, u, xr, ur, w)
    n1 = NP + 2 * NX
    carry = ca.SX.sym("carry", n1 * (2 if exact else 1))
    P, p, lam = _symmetric(carry[:NP]), carry[NP : NP + NX], carry[NP + NX : n1]
    K, sigma, Huu, P_new, p_new, lam_new, slope = _riccati(A, B, Q, R, ca.SX.zeros(1, NX), q, r, P, p, lam)
    carry_new = [_upper(P_new), p_new, lam_new]
    if exact:
        Pe, pe, lame = _symmetric(carry[n1 : n1 + NP]), carry[n1 + NP : n1 + NP + NX], carry[n1 + NP + NX :]
        H = mat(model.hess(x, u, lam), NX + NU, NX + NU)  # lam: the Gauss-Newton closed-loop costate
        K, sigma, Huu, Pe_new, pe_new, lame_new, slope = _riccati(
            A, B, Q + alpha * H[:NX, :NX], R + alpha * H[NX, NX], alpha * H[NX:, :NX], q, r, Pe, pe, lame)
        carry_new += [_upper(Pe_new), pe_new, lame_new]
    outputs = [ca.vertcat(*carry_new), ca.vertcat(ca.vec(K.T), sigma, Huu, slope)]
    inputs = [carry, x, u, xr, ur, w] + ([alpha] if exact else [])
    return ca.Function("newton_backward" + ("_exact" if exact else ""), inputs, outputs)


def _update_kernel(model, with_direction):
    """Forward stage of the closed-loop update ``u_t = u_t + gamma sigma_t + K_t (x_new_t - x_t)``: the new
    state and input, the stage's cost and its accurate difference ``1/2 (a - b)' W (a + b - 2 ref)``.

    ``with_direction`` also propagates the linearized closed loop of the direction, ``du = sigma + K dx``,
    ``dx+ = A dx + B du`` (the Jacobians recomputed from ``x_t, u_t``), for ``||du||``.
    """
    xn, x, u, xr, ur = ca.SX.sym("xn", NX), ca.SX.sym("x", NX), ca.SX.sym("u"), ca.SX.sym("xr", NX), ca.SX.sym("ur")
    K, sigma, w, gamma = ca.SX.sym("K", NX), ca.SX.sym("sigma"), ca.SX.sym("w", NW), ca.SX.sym("gamma")
    Q, R = mat(w[: NX * NX], NX, NX), w[NX * NX]
    un = u + gamma * sigma + ca.dot(K, xn - x)
    diff = 0.5 * ca.dot(xn - x, Q @ (xn + x - 2 * xr)) + 0.5 * R * (un - u) * (un + u - 2 * ur)
    stage = 0.5 * ca.dot(xn - xr, Q @ (xn - xr)) + 0.5 * R * (un - ur) ** 2
    carry_in, carry_out, outs = [xn], [model.step(xn, un)], [un, stage, diff]
    if with_direction:
        dx = ca.SX.sym("dx", NX)
        A_flat, B = model.jac(x, u)
        du = sigma + ca.dot(K, dx)
        carry_in.append(dx)
        carry_out.append(mat(A_flat, NX, NX) @ dx + B * du)
        outs.append(du)
    carry = ca.vertcat(*carry_in)
    name = "newton_update" + ("_direction" if with_direction else "")
    fn = ca.Function("stage", [xn] + carry_in[1:] + [x, u, K, sigma, xr, ur, w, gamma],
                     [ca.vertcat(*carry_out), ca.vertcat(*outs)])
    c = ca.SX.sym("carry", carry.numel())
    args = [c[:NX]] + ([c[NX:]] if with_direction else [])
    stage_in = [x, u, K, sigma, xr, ur, w, gamma]
    result = fn(*args, *stage_in)
    return ca.Function(name, [c] + stage_in, list(result))


@functools.lru_cache(maxsize=32)
def _kernels(model, hessian):
    """The compiled kernels of a model (size-independent, see ``fastcall.Sweep``)."""
    return dict(backward=_backward_kernel(model, hessian == "exact"), update=_update_kernel(model, False),
                first=_update_kernel(model, True))


class Workspace:
    """The kernels and buffers of Newton's method for one model, horizon and Hessian.

    ``Workspace(model, N, hessian)`` compiles (or loads) the kernels; ``solve``
    builds one when it is given none. Reusing a workspace for several solves
    of the same size saves that time; its buffers are overwritten by each.
    """

    def __init__(self, model, N, hessian=HESSIANS[0]):
        if hessian not in HESSIANS:
            raise InputError(f"hessian must be one of {HESSIANS}, got {hessian!r}")
        t0 = time.perf_counter()
        self.model, self.N, self.hessian = model, int(N), hessian
        kernels = _kernels(model, hessian)
        constants = (5, 6) if hessian == "exact" else (5,)  # the weights w (and the exact Hessian's alpha)
        self.backward = Sweep(kernels["backward"], accumulate=True, constant=constants)
        self.update = Sweep(kernels["update"], accumulate=True, constant=(7, 8))
        self.first = Sweep(kernels["first"], accumulate=True, constant=(7, 8))
        for sweep in (self.backward, self.update, self.first):
            sweep.prepare(self.N - 1)
        # outputs that the sweeps write in place every iteration, padded to whole chunks (no copies)
        rows = -(-(self.N - 1) // CHUNKS[-1]) * CHUNKS[-1]
        self._stages = np.empty((rows, NX + 3))
        self._carries = np.empty((rows, 2 * NX))
        self._out = np.empty((rows, 4))
        self._out3 = np.empty((rows, 3))
        self.setup_time_s = time.perf_counter() - t0

    def bind(self, cost):
        """Write the cost's references and weights into the buffers (once per solve)."""
        steps = self.N - 1
        if cost.N != self.N:
            raise InputError(f"cost has {cost.N} samples, the workspace {self.N}")
        w = np.concatenate([cost.Q.ravel(), cost.R.ravel()])
        for sweep, index in ((self.backward, 5), (self.update, 7), (self.first, 7)):
            sweep.set_constant(index, w)
        self.cost = cost
        self.xr_rev = np.ascontiguousarray(cost.x_ref[steps - 1 :: -1])
        self.ur_rev = np.ascontiguousarray(cost.u_ref[steps - 1 :: -1])
        self.xr = cost.x_ref[:steps]
        self.ur = cost.u_ref[:steps]

    def rollout(self, x, u, K, sigma, gamma, direction=False):
        """The closed-loop update of ``(x, u)`` with step ``gamma`` on the model: a ``Rollout``.

        ``K (N-1, 4)`` and ``sigma (N-1,)`` as ``backward_sweep`` returns them; with ``direction`` the
        rollout also propagates the direction's linearized closed loop, for its ``du``.
        """
        cost = self.cost
        steps = self.N - 1
        x_new = np.empty_like(x)
        x_new[0] = x[0]
        if direction:
            self.first.set_constant(8, gamma)
            self.first(np.concatenate([x[0], np.zeros(NX)]), x[:-1], u, K, sigma, self.xr, self.ur,
                       out=[self._carries, self._out])
            x_new[1:] = self._carries[:steps, :NX]
            out = self._out[:steps]
        else:
            self.update.set_constant(8, gamma)
            self.update(x[0], x[:-1], u, K, sigma, self.xr, self.ur, out=[x_new[1:], self._out3])
            out = self._out3[:steps]
        u_new = out[:, 0].copy()
        with np.errstate(all="ignore"):
            e_end = x_new[-1] - cost.x_ref[-1]
            total = float(out[:, 1].sum() + 0.5 * e_end @ cost.QT @ e_end)
            ddx = x_new[-1] - x[-1]
            diff = float(out[:, 2].sum() + 0.5 * ddx @ cost.QT @ (x_new[-1] + x[-1] - 2 * cost.x_ref[-1]))
        if not (np.isfinite(total) and np.isfinite(diff)):
            total = diff = np.inf
        return Rollout(x_new, u_new, total, diff, out[:, 3].copy() if direction else None)

    def backward_sweep(self, x, u, alpha=1.0):
        """The backward sweep at ``(x, u)``: ``(K (N-1, 4), sigma (N-1,), dJ, min Huu)``, fresh arrays."""
        cost = self.cost
        steps = self.N - 1
        qT = cost.QT @ (x[-1] - cost.x_ref[-1])
        triple = [upper_triangle(cost.QT), qT, qT]  # P, p and the costate at the last sample
        if self.hessian == "exact":
            triple = triple * 2
            self.backward.set_constant(6, alpha)
        x_rev = np.ascontiguousarray(x[steps - 1 :: -1])
        u_rev = np.ascontiguousarray(u[::-1])
        self.backward(np.concatenate(triple), x_rev, u_rev, self.xr_rev, self.ur_rev, carries=False,
                      out=[self._stages])
        stages = self._stages[steps - 1 :: -1]
        Huu = stages[:, NX + 1]
        min_huu = float(np.min(Huu)) if np.all(np.isfinite(Huu)) else -np.inf
        return (np.ascontiguousarray(stages[:, :NX]), np.ascontiguousarray(stages[:, NX]),
                float(stages[:, NX + 2].sum()), min_huu)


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


def _direction(ws, x, u, reg, alphas):
    """The backward sweep of one iteration; with the exact Hessian, ``alpha`` is halved until it is well
    posed (each iteration's ``alpha`` is appended to ``alphas``). Returns ``(K, sigma, dJ, min Huu)``."""
    if ws.hessian == "gauss-newton":
        return ws.backward_sweep(x, u)
    alpha = 1.0
    for _ in range(ALPHA_TRIALS):
        K, sigma, dJ, min_huu = ws.backward_sweep(x, u, alpha)
        if min_huu >= reg:
            break
        alpha /= 2
    else:
        alpha = 0.0
        K, sigma, dJ, min_huu = ws.backward_sweep(x, u, alpha)
    alphas.append(alpha)
    return K, sigma, dJ, min_huu


def armijo_accepts(decrease, gamma, dJ, J, c):
    """The Armijo test ``J(gamma) - J <= c gamma dJ``, relaxed by ``ROUNDING_SLACK |J|`` for rounding."""
    return decrease <= c * gamma * dJ + ROUNDING_SLACK * abs(J)


def _line_search(ws, armijo, x, u, J, K, sigma, dJ, first):
    """Armijo backtracking from ``first``, the ``Rollout`` at ``gamma0`` (done with the direction).
    Returns ``(accepted gamma or None, trials (n, 2), the accepted Rollout or None)``."""
    gamma = armijo.gamma0
    trials = []
    for i in range(armijo.max_backtracks + 1):
        trial = first if i == 0 else ws.rollout(x, u, K, sigma, gamma)
        trials.append((gamma, J + trial.decrease))
        if armijo_accepts(trial.decrease, gamma, dJ, J, armijo.c):
            return gamma, np.array(trials), trial
        gamma *= armijo.beta
    return None, np.array(trials), None


class _History:
    """What ``solve`` records at each iterate, and the ``NewtonResult`` made of it."""

    def __init__(self, start):
        self.x, self.u, self.J = start.x, start.u, start.J
        self.costs, self.norms, self.slopes, self.gammas, self.trials = [start.J], [], [], [], []
        self.xs, self.us, self.directions, self.alphas = [start.x], [start.u], [], []

    def accept(self, gamma, trial):
        self.x, self.u, self.J = trial.x, trial.u, trial.J
        self.costs.append(trial.J)
        self.gammas.append(gamma)
        self.xs.append(trial.x)
        self.us.append(trial.u)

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
        K, sigma, dJ, min_huu = _direction(ws, x, u, reg, hist.alphas)
        # the rollout at gamma0 also propagates the direction's linearized closed loop: du and its norm
        first = ws.rollout(x, u, K, sigma, armijo.gamma0, direction=True)
        norm = float(np.linalg.norm(first.du))
        hist.norms.append(norm)
        hist.slopes.append(dJ)
        hist.directions.append(Direction(K=K[:, None, :], sigma=sigma, du=first.du, dJ=dJ))
        if not (min_huu > 0 and np.isfinite(dJ) and np.isfinite(norm)):
            return "diverged", f"no finite descent direction at iteration {k} (min R + B'PB = {min_huu:.3e})", k
        if norm <= tol:
            return "converged", f"||du|| {norm:.2e} <= tol {tol:.1e} after {k} iterations", k
        if k == max_iter:
            return "max_iter", f"||du|| {norm:.2e} > tol {tol:.1e} after {k} iterations", k
        gamma, trials, accepted = _line_search(ws, armijo, x, u, J, K, sigma, dJ, first)
        hist.trials.append(trials)
        if log is not None:
            step = "no step" if gamma is None else f"gamma {gamma:.4f}"
            log(f"iteration {k:2d}: J = {J:.10e}  ||du|| {norm:.2e}  dJ {dJ:.2e}  {step} "
                f"({len(trials)} trial{'s' if len(trials) > 1 else ''})  {time.perf_counter() - t_start:.3f} s")
        if gamma is None:
            return "line_search_failed", f"Armijo found no step in {len(trials)} trials at iteration {k} " \
                                         f"(dJ = {dJ:.3e})", k
        hist.accept(gamma, accepted)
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
    steps = cost.N - 1
    x = np.zeros((cost.N, NX))
    x[0] = x0
    hist = _History(ws.rollout(x, u, np.zeros((steps, NX)), np.zeros(steps), 0.0))  # the rollout of u_init
    if np.isfinite(hist.J):
        status, message, k = _iterate(ws, armijo, tol, max_iter, reg, hist, log, t_start)
    else:
        status, message, k = "diverged", "the rollout of u_init is not finite", 0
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
    K, sigma, _, _ = _direction(ws, x, u, reg, [])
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
