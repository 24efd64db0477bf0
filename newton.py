"""Newton's method for optimal control in closed-loop form (Tasks 1 and 2).

Problem (SPEC section 3): minimize the tracking cost ``J(x, u)`` of
``cost.TrackingCost`` subject to ``x_{k+1} = f(x_k, u_k)``, ``x_0`` given.

One iteration at the feasible trajectory ``(x^k, u^k)``:

1. Linearize: ``A_t, B_t`` of the step along ``(x^k, u^k)``.
2. Costates ``lambda_{N-1} = qT``, ``lambda_t = q_t + A_t' lambda_{t+1}``; the
   gradient of the reduced cost is ``grad_t = r_t + B_t' lambda_{t+1}``.
3. Descent direction: the affine LQR with the cost's Hessians ``Q, R, QT``
   (Gauss-Newton, the default) or, with ``hessian="exact"``, the Hessian of
   the Lagrangian ``Q + sum lambda_{t+1}' d2f_t``, its second-order term
   scaled down only where the Riccati recursion would not be well posed.
   It gives gains ``K_t``, feed-forward ``sigma_t`` and, rolled out from
   ``dx_0 = 0``, the direction ``du``; ``dJ = sum_t grad_t du_t < 0``.
4. Armijo line search on the closed-loop rollout of the non-linear model,
   ``u_t = u_t^k + gamma sigma_t + K_t (x_t - x_t^k)``: from ``gamma0 = 1``,
   multiply by ``beta`` until ``J(gamma) <= J + c gamma dJ`` (relaxed by
   ``ROUNDING_SLACK |J|`` for rounding, see there).

It stops when ``||du||_2 <= tol`` (``converged``), after ``max_iter`` steps
(``max_iter``), when Armijo fails in ``max_backtracks`` trials
(``line_search_failed``), or on NaN or Inf (``diverged``). In every case the
result holds the best (last accepted) iterate and the whole history.
"""

import dataclasses
import functools
import time

import casadi as ca
import numpy as np

import dynamics
from dynamics import DT, NU, NX, PARAMETER_SETS
from fastcall import buffered_sweep, mat
from ltv_solver_LQR import lqr_rollout, solve_lqr

HESSIANS = ("gauss-newton", "exact")
STATUSES = ("converged", "max_iter", "line_search_failed", "diverged")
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
            raise ValueError(f"Armijo.gamma0 must be in (0, 1], got {self.gamma0!r}")
        if not 0 < self.beta < 1:
            raise ValueError(f"Armijo.beta must be in (0, 1), got {self.beta!r}")
        if not 0 < self.c < 1:
            raise ValueError(f"Armijo.c must be in (0, 1), got {self.c!r}")
        if int(self.max_backtracks) != self.max_backtracks or self.max_backtracks < 0:
            raise ValueError(f"Armijo.max_backtracks must be a non-negative integer, got {self.max_backtracks!r}")


@dataclasses.dataclass
class Direction:
    """The descent direction of one iteration (what a line-search plot needs)."""

    K: np.ndarray  # (N-1, 1, 4) gains
    sigma: np.ndarray  # (N-1,) feed-forward
    du: np.ndarray  # (N-1,) input direction of the linearized problem
    dJ: float  # directional derivative of J along du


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
    solve_time_s: float
    hessian: str

    @property
    def converged(self):
        return self.status == "converged"

    @property
    def cost(self):
        return float(self.cost_history[-1])


# --------------------------------------------------------------------------
# Compiled costate sweep.
# --------------------------------------------------------------------------


def _costate_step():
    lam = ca.SX.sym("lam", NX)
    data = ca.SX.sym("data", NX * NX + NX * NU + NX + NU)
    A = mat(data[: NX * NX], NX, NX)
    B = mat(data[NX * NX : NX * NX + NX * NU], NX, NU)
    q = data[NX * NX + NX * NU : NX * NX + NX * NU + NX]
    r = data[-NU:]
    return ca.Function("costate_step", [lam, data], [q + A.T @ lam, r + B.T @ lam])


@functools.lru_cache(maxsize=16)
def _costate_sweep(T):
    return buffered_sweep(_costate_step(), T, accumulate=True)


def costates(A, B, grads):
    """Costates ``lambda (N, 4)`` and the reduced gradient ``dJ/du (N-1,)``.

    ``A (N-1, 4, 4)``, ``B (N-1, 4, 1)``, ``grads`` a ``cost.CostGradients``.
    ``lambda[N-1] = qT``, ``lambda[t] = q_t + A_t' lambda[t+1]``, and
    ``dJ/du_t = r_t + B_t' lambda[t+1]``.
    """
    T = A.shape[0]
    data = np.concatenate([A.reshape(T, -1), B.reshape(T, -1), grads.q, grads.r], axis=1)[::-1]
    lam, grad = _costate_sweep(T)(grads.qT, data)
    lam = np.vstack([lam.reshape(T, NX)[::-1], grads.qT])
    return lam, grad[::-1].copy()


def reduced_gradient(cost, x, u, params=PARAMETER_SETS[1], dt=DT, method="euler"):
    """Gradient ``dJ/du (N-1,)`` of the cost of the rollout of ``u`` from ``x[0]``.

    ``x (N, 4)`` must be the rollout of ``u (N-1,)``; the gradient is that of
    ``u -> J(rollout(u), u)``, by the costates.
    """
    x, u = cost.check_trajectory(x, u)
    A, B = dynamics.model(params, dt, method).buffered("jac", len(u))(x[:-1], u)
    lam, grad = costates(A.reshape(-1, NX, NX), B.reshape(-1, NX, NU), cost.gradients(x, u))
    return grad


def default_armijo(hessian):
    """The line-search parameters used when ``solve`` is given none.

    Gauss-Newton uses the SPEC's ``c = 0.5``. For the exact Hessian the full
    step satisfies ``J(1) = J + dJ / 2 + O(|du|^3)``: with ``c = 1/2`` it sits
    on the Armijo boundary to second order, and third-order terms decide
    whether the quadratic tail appears. Any ``c < 1/2`` accepts the full step
    near the optimum (Nocedal and Wright, Theorem 3.6), so the exact Hessian
    uses ``c = 0.25``.
    """
    if hessian not in HESSIANS:
        raise ValueError(f"hessian must be one of {HESSIANS}, got {hessian!r}")
    return Armijo() if hessian == "gauss-newton" else Armijo(c=0.25)


def _update(mdl, cost, x, u, K, sigma, gamma):
    """The closed-loop update ``u_t = u_t + gamma sigma_t + K_t (x_t^new - x_t)`` rolled out on the model.

    Returns ``(x_new (N, 4), u_new (N-1,), J_new - J)``; the difference is
    ``inf`` when the rollout blows up.
    """
    x_new, u_new = mdl.rollout(x[0], x, u + gamma * sigma, K)
    if not np.all(np.isfinite(x_new)):
        return x_new, u_new, np.inf
    with np.errstate(over="ignore", invalid="ignore"):
        decrease = cost.difference(x_new, u_new, x, u)
    return x_new, u_new, decrease if np.isfinite(decrease) else np.inf


def _exact_newton_lqr(A, B, cost, grads, H, reg):
    """The LQR of the exact Newton step, regularized only where it must be.

    The stage blocks are ``[[Q, 0], [0, R]] + alpha H_t`` with ``H_t`` the
    Hessian of ``lambda_{t+1}' f_t``. With ``alpha = 1`` (exact) the Riccati
    recursion is well posed exactly when the reduced Hessian is positive
    definite (every ``R + B' P B > 0``), which holds near a strict local
    minimum even where single stage blocks are indefinite. Far from it,
    ``alpha`` is halved until the recursion is well posed, and is 0 (the
    Gauss-Newton step, always well posed) after ``ALPHA_TRIALS`` halvings.
    Returns ``(LQRSolution, alpha)``.
    """
    alpha = 1.0
    for _ in range(ALPHA_TRIALS):
        W = alpha * H
        W[:, :NX, :NX] += cost.Q
        W[:, NX:, NX:] += cost.R
        try:
            sol = solve_lqr(A, B, W[:, :NX, :NX], W[:, NX:, NX:], cost.QT, q=grads.q, r=grads.r,
                            S=W[:, NX:, :NX], qT=grads.qT)
            if sol.min_Huu_eig >= reg:
                return sol, alpha
        except ValueError:
            pass
        alpha /= 2
    return solve_lqr(A, B, cost.Q, cost.R, cost.QT, q=grads.q, r=grads.r, qT=grads.qT), 0.0


def solve(
    cost,
    x0,
    u_init,
    params=PARAMETER_SETS[1],
    dt=DT,
    method="euler",
    tol=1e-6,
    max_iter=20,
    hessian="gauss-newton",
    armijo=None,
    reg=1e-8,
    log=None,
):
    """Newton's method in closed-loop form for the tracking problem ``cost``.

    Parameters
    ----------
    cost : cost.TrackingCost
        Weights and references over ``N`` samples.
    x0 : (4,) initial state.
    u_init : (N-1,) initial inputs; the initial trajectory is their rollout,
        so every iterate is feasible.
    tol : stop when ``||du||_2 <= tol``.
    max_iter : at most this many Newton steps.
    hessian : ``"gauss-newton"`` or ``"exact"``.
    armijo : line-search parameters; default ``Armijo()`` (``gamma0 = 1``,
        ``beta = 0.7``, ``c = 0.5``) for Gauss-Newton and ``default_armijo``
        of the exact Hessian (``c = 0.25``, see there).
    reg : smallest ``R + B' P B`` accepted with the exact Hessian.
    log : optional callable taking one line per iteration.

    Returns
    -------
    NewtonResult
    """
    if hessian not in HESSIANS:
        raise ValueError(f"hessian must be one of {HESSIANS}, got {hessian!r}")
    if not (isinstance(tol, (int, float)) and np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive number, got {tol!r}")
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or max_iter < 0:
        raise ValueError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (NX,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be a finite array of shape (4,), got {x0!r}")
    u = np.asarray(u_init, dtype=float).reshape(-1)
    if u.shape != (cost.N - 1,) or not np.all(np.isfinite(u)):
        raise ValueError(f"u_init must be a finite array of shape ({cost.N - 1},), got shape {u.shape}")

    armijo = default_armijo(hessian) if armijo is None else armijo
    t_start = time.perf_counter()
    mdl = dynamics.model(params, dt, method)
    T = cost.N - 1
    jac = mdl.buffered("jac", T)
    hess = mdl.buffered("hess", T) if hessian == "exact" else None
    zero_K = np.zeros((T, NX))

    x, _ = mdl.rollout(x0, np.zeros((T, NX)), u, zero_K)
    with np.errstate(over="ignore", invalid="ignore"):
        J = cost.total(x, u)
    hist = dict(cost=[J], norm=[], dJ=[], gamma=[], trials=[], x=[x], u=[u], directions=[], alpha=[])
    status, message = None, ""
    if not np.isfinite(J):
        status, message = "diverged", "the rollout of u_init is not finite"

    k = 0
    while status is None:
        A_flat, B_flat = jac(x[:-1], u)
        A, B = A_flat.reshape(T, NX, NX), B_flat.reshape(T, NX, NU)
        grads = cost.gradients(x, u)
        lam, grad = costates(A, B, grads)
        try:
            if hessian == "exact":
                (H,) = hess(x[:-1], u, lam[1:])
                sol, alpha = _exact_newton_lqr(A, B, cost, grads, H.reshape(T, NX + NU, NX + NU), reg)
                hist["alpha"].append(alpha)
            else:
                sol = solve_lqr(A, B, cost.Q, cost.R, cost.QT, q=grads.q, r=grads.r, qT=grads.qT)
        except ValueError as err:
            status, message = "diverged", f"descent direction failed at iteration {k}: {err}"
            break
        du = lqr_rollout(sol, A, B, np.zeros(NX)).u[:, 0]
        dJ = float(grad @ du)
        norm = float(np.linalg.norm(du))
        sigma = sol.sigma[:, 0]
        hist["norm"].append(norm)
        hist["dJ"].append(dJ)
        hist["directions"].append(Direction(K=sol.K, sigma=sigma, du=du, dJ=dJ))
        if not (np.isfinite(dJ) and np.isfinite(norm)):
            status, message = "diverged", f"non-finite descent direction at iteration {k}"
            break
        if norm <= tol:
            status, message = "converged", f"||du|| = {norm:.3e} <= tol = {tol:.1e} after {k} iterations"
            break
        if k == max_iter:
            status, message = "max_iter", f"||du|| = {norm:.3e} > tol = {tol:.1e} after {k} iterations"
            break

        gamma = armijo.gamma0
        trials = []
        accepted = None
        for _ in range(armijo.max_backtracks + 1):
            x_new, u_new, decrease = _update(mdl, cost, x, u, sol.K, sigma, gamma)
            J_new = J + decrease
            trials.append((gamma, J_new))
            if decrease <= armijo.c * gamma * dJ + ROUNDING_SLACK * abs(J):
                accepted = gamma
                break
            gamma *= armijo.beta
        hist["trials"].append(np.array(trials))
        if accepted is None:
            status = "line_search_failed"
            message = f"Armijo found no step in {len(trials)} trials at iteration {k} (dJ = {dJ:.3e})"
            break
        x, u, J = x_new, u_new, cost.total(x_new, u_new)
        k += 1
        hist["cost"].append(J)
        hist["gamma"].append(accepted)
        hist["x"].append(x)
        hist["u"].append(u)
        if log is not None:
            log(
                f"iter {k:2d}  J = {J:.10e}  ||du|| = {norm:.3e}  gamma = {accepted:.4f}  "
                f"dJ = {dJ:.3e}  t = {time.perf_counter() - t_start:.3f} s"
            )

    result = NewtonResult(
        x=x,
        u=u,
        status=status,
        message=message,
        iterations=k,
        cost_history=np.array(hist["cost"]),
        descent_norm_history=np.array(hist["norm"]),
        dJ_history=np.array(hist["dJ"]),
        step_sizes=np.array(hist["gamma"]),
        armijo_trials=hist["trials"],
        x_history=hist["x"],
        u_history=hist["u"],
        directions=hist["directions"],
        hessian_scale=np.array(hist["alpha"]),
        solve_time_s=time.perf_counter() - t_start,
        hessian=hessian,
    )
    if log is not None:
        log(f"{status}: {message}; J = {result.cost:.10e}; {result.solve_time_s:.3f} s")
    return result


def line_search_profile(result, iteration, cost, gammas, params=PARAMETER_SETS[1], dt=DT, method="euler"):
    """True cost ``J(gamma)`` of the closed-loop update of ``iteration`` on the grid ``gammas``.

    Returns ``J (len(gammas),)``; what the Armijo plots draw.
    """
    d = result.directions[iteration]
    x, u = result.x_history[iteration], result.u_history[iteration]
    mdl = dynamics.model(params, dt, method)
    J = result.cost_history[iteration]
    return np.array([J + _update(mdl, cost, x, u, d.K, d.sigma, gamma)[2] for gamma in gammas])
