"""Finite-horizon, time-varying, affine LQR by the backward Riccati recursion.

Problem, over ``T`` steps (the argument ``steps``) with ``n`` states and ``m`` inputs::

    minimize  sum_{t=0}^{T-1} [ 1/2 x_t' Q_t x_t + 1/2 u_t' R_t u_t + u_t' S_t x_t
                                + q_t' x_t + r_t' u_t ]
              + 1/2 x_T' QT x_T + qT' x_T
    subject to x_{t+1} = A_t x_t + B_t u_t + c_t,   x_0 given.

Shapes: ``A (T, n, n)``, ``B (T, n, m)``, ``Q (T, n, n)``, ``R (T, m, m)``,
``S (T, m, n)``, ``q (T, n)``, ``r (T, m)``, ``c (T, n)``, ``QT (n, n)``,
``qT (n,)``. ``Q``, ``R`` and ``S`` may also be given once, ``(n, n)``,
``(m, m)``, ``(m, n)``, for all stages.

The optimal policy is ``u_t = K_t x_t + sigma_t`` with, backward from
``P_T = QT``, ``p_T = qT``::

    H_uu = R_t + B_t' P_{t+1} B_t          H_ux = S_t + B_t' P_{t+1} A_t
    h_u  = r_t + B_t' (P_{t+1} c_t + p_{t+1})
    K_t  = -H_uu^{-1} H_ux                 sigma_t = -H_uu^{-1} h_u
    P_t  = Q_t + A_t' P_{t+1} A_t + H_ux' K_t
    p_t  = q_t + A_t' (P_{t+1} c_t + p_{t+1}) + H_ux' sigma_t

and the value function is ``1/2 x' P_t x + p_t' x + const``. The recursion
runs as one compiled CasADi ``mapaccum`` (milliseconds for 6100 steps), built
once per ``(n, m, steps)`` and cached.
"""

import functools
from typing import NamedTuple

import casadi as ca
import numpy as np

from flexlink.base.errors import InputError, NumericalError
from flexlink.base.fastcall import Sweep, flat, mat


class LQRSolution(NamedTuple):
    """Policy and value function of an affine LQR."""

    K: np.ndarray  # (steps, m, n) feedback gains
    sigma: np.ndarray  # (steps, m) feed-forward terms
    P: np.ndarray  # (steps+1, n, n) value function Hessians, P[steps] = QT
    p: np.ndarray  # (steps+1, n) value function gradients, p[steps] = qT
    min_Huu_eig: float  # smallest eigenvalue of R + B' P B over the horizon (> 0: well posed)


class LQRTrajectory(NamedTuple):
    """States and inputs of the closed loop of an LQR policy."""

    x: np.ndarray  # (steps+1, n)
    u: np.ndarray  # (steps, m)


def riccati_stage(P, p, A, B, Q, R, S, q, r, c):
    """One backward step of the affine LQR, ``(P, p)_{t+1} -> (P, p)_t``, on CasADi matrices.

    The formulas of the module docstring: ``P (n, n)``, ``p (n, 1)``, ``A (n, n)``, ``B (n, m)``,
    ``Q (n, n)``, ``R (m, m)``, ``S (m, n)``, ``q (n, 1)``, ``r (m, 1)``, ``c (n, 1)``. Returns
    ``(K (m, n), sigma (m, 1), Huu (m, m), P_t, p_t)``; ``P_t`` is symmetric up to rounding, and the
    caller chooses how to carry it. The one definition of the step: the TV-LQR sweep below, Newton's
    backward kernel and the MPC's window gains all build on it.
    """
    PB = P @ B
    Huu = R + B.T @ PB
    Hux = S + PB.T @ A
    Pc_p = P @ c + p
    hu = r + B.T @ Pc_p
    if B.shape[1] == 1:  # a scalar input: divide, as the module docstring writes it
        K, sigma = -Hux / Huu, -hu / Huu
    else:
        Huu_inv = ca.inv(Huu)
        K, sigma = -Huu_inv @ Hux, -Huu_inv @ hu
    P_new = Q + A.T @ P @ A + Hux.T @ K
    p_new = q + A.T @ Pc_p + Hux.T @ sigma
    return K, sigma, Huu, P_new, p_new


STAGE_SIZES = ("A", "B", "Q", "R", "S", "q", "r", "c")  # the order of a stage's data in the sweeps


def _stage_sizes(n, m):
    return {"A": n * n, "B": n * m, "Q": n * n, "R": m * m, "S": m * n, "q": n, "r": m, "c": n}


@functools.lru_cache(maxsize=16)
def riccati_step(n, m):
    """``riccati_stage`` as a CasADi function ``(Pp, data) -> (Pp_t, policy)`` on flat row-major vectors.

    ``Pp = [P, p]`` (``n n + n``), ``data`` the stage's ``A, B, Q, R, S, q, r, c`` in that order;
    ``Pp_t`` holds the symmetrized ``P_t`` and ``p_t``, ``policy = [K, sigma, Huu]``.
    """
    sizes = _stage_sizes(n, m)
    Pp = ca.SX.sym("Pp", n * n + n)
    data = ca.SX.sym("data", sum(sizes.values()))
    parts = dict(zip(STAGE_SIZES, ca.vertsplit(data, list(np.cumsum([0] + [sizes[k] for k in STAGE_SIZES])))))
    shapes = {"A": (n, n), "B": (n, m), "Q": (n, n), "R": (m, m), "S": (m, n)}
    mats = {k: mat(parts[k], *shapes[k]) if k in shapes else parts[k] for k in STAGE_SIZES}
    K, sigma, Huu, P_new, p_new = riccati_stage(mat(Pp[: n * n], n, n), Pp[n * n :], **mats)
    P_new = (P_new + P_new.T) / 2
    return ca.Function("riccati_step", [Pp, data], [ca.vertcat(flat(P_new), p_new),
                                                    ca.vertcat(flat(K), sigma, flat(Huu))])


@functools.lru_cache(maxsize=16)
def _riccati_sweep(n, m):
    return Sweep(riccati_step(n, m), accumulate=True)


def _forward_step(n, m):
    x = ca.SX.sym("x", n)
    data = ca.SX.sym("data", n * n + n * m + m * n + m + n)
    sizes = [n * n, n * m, m * n, m, n]
    parts = ca.vertsplit(data, list(np.cumsum([0] + sizes)))
    A, B, K, sigma, c = mat(parts[0], n, n), mat(parts[1], n, m), mat(parts[2], m, n), parts[3], parts[4]
    u = K @ x + sigma
    return ca.Function("lqr_forward_step", [x, data], [A @ x + B @ u + c, u])


@functools.lru_cache(maxsize=16)
def _forward_sweep(n, m):
    return Sweep(_forward_step(n, m), accumulate=True)


def _stage_array(name, value, steps, shape):
    """Broadcast a per-stage or time-invariant argument to ``(steps,) + shape``."""
    value = np.asarray(value, dtype=float)
    if value.shape == shape:
        return np.broadcast_to(value, (steps,) + shape)
    if value.shape != (steps,) + shape:
        raise InputError(f"{name} must have shape {shape} or {(steps,) + shape}, got {value.shape}")
    return value


def _check_finite(**arrays):
    for name, value in arrays.items():
        if not np.all(np.isfinite(value)):
            raise InputError(f"{name} must be finite, got NaN or Inf")


def solve_lqr(A, B, Q, R, QT, q=None, r=None, S=None, qT=None, c=None):
    """Solve the affine, time-varying LQR of this module's docstring.

    Returns an ``LQRSolution``. ``q``, ``r``, ``S``, ``qT`` and ``c`` default
    to zero. Raises ``errors.InputError`` on wrong shapes or non-finite data,
    and ``errors.NumericalError`` (status ``not_well_posed``) when
    ``R + B' P B`` is not positive definite at some stage.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise InputError(f"A must have shape (steps, n, n), got {A.shape}")
    steps, n = A.shape[0], A.shape[1]
    if steps < 1:
        raise InputError("A must hold at least one stage, got steps = 0")
    if B.ndim != 3 or B.shape[:2] != (steps, n):
        raise InputError(f"B must have shape ({steps}, {n}, m), got {B.shape}")
    m = B.shape[2]
    Q = _stage_array("Q", Q, steps, (n, n))
    R = _stage_array("R", R, steps, (m, m))
    S = _stage_array("S", np.zeros((m, n)) if S is None else S, steps, (m, n))
    q = _stage_array("q", np.zeros(n) if q is None else q, steps, (n,))
    r = _stage_array("r", np.zeros(m) if r is None else r, steps, (m,))
    c = _stage_array("c", np.zeros(n) if c is None else c, steps, (n,))
    QT = np.asarray(QT, dtype=float)
    qT = np.zeros(n) if qT is None else np.asarray(qT, dtype=float)
    if QT.shape != (n, n):
        raise InputError(f"QT must have shape ({n}, {n}), got {QT.shape}")
    if qT.shape != (n,):
        raise InputError(f"qT must have shape ({n},), got {qT.shape}")
    _check_finite(A=A, B=B, Q=Q, R=R, S=S, q=q, r=r, c=c, QT=QT, qT=qT)

    # The sweep runs backward: stage steps-1 first.
    data = np.concatenate(
        [arr[::-1].reshape(steps, -1) for arr in (A, B, Q, R, S, q, r, c)], axis=1
    )
    terminal = np.concatenate([QT.ravel(), qT])
    Pp, policy = _riccati_sweep(n, m)(terminal, data)
    Pp = Pp.reshape(steps, n * n + n)[::-1]
    policy = policy.reshape(steps, m * n + m + m * m)[::-1]
    P = np.concatenate([Pp[:, : n * n].reshape(steps, n, n), QT[None]], axis=0)
    p = np.concatenate([Pp[:, n * n :], qT[None]], axis=0)
    K = policy[:, : m * n].reshape(steps, m, n)
    sigma = policy[:, m * n : m * n + m].copy()
    Huu = policy[:, m * n + m :].reshape(steps, m, m)
    min_eig = float(Huu[:, 0, 0].min()) if m == 1 else float(np.linalg.eigvalsh(Huu).min())
    if not min_eig > 0:
        raise NumericalError("not_well_posed", f"LQR not well posed: R + B' P B has eigenvalue {min_eig:.3e} <= 0")
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(P))):
        raise NumericalError("not_finite", "LQR recursion produced NaN or Inf")
    return LQRSolution(K=K, sigma=sigma, P=P, p=p, min_Huu_eig=min_eig)


def lqr_rollout(solution, A, B, x0, c=None):
    """Closed loop of the policy ``u_t = K_t x_t + sigma_t`` on the affine model.

    ``x0 (n,)``; returns an ``LQRTrajectory`` with ``x (steps+1, n)``, ``u (steps, m)``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    steps, n, m = B.shape
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (n,):
        raise InputError(f"x0 must have shape ({n},), got {x0.shape}")
    c = _stage_array("c", np.zeros(n) if c is None else c, steps, (n,))
    stages = [A, B, solution.K, solution.sigma]
    data = np.concatenate([a.reshape(steps, -1) for a in stages] + [c], axis=1)
    xs, us = _forward_sweep(n, m)(x0, data)
    return LQRTrajectory(x=np.vstack([x0, xs.reshape(steps, n)]), u=us.reshape(steps, m))


def dare(A, B, Q, R, tol=1e-13, max_iter=100):
    """Stabilizing solution ``P`` of the discrete algebraic Riccati equation.

    ``P = Q + A' P A - A' P B (R + B' P B)^{-1} B' P A`` for ``A (n, n)``,
    ``B (n, m)``, ``Q (n, n)``, ``R (m, m)`` with ``R`` positive definite, by
    the structured doubling algorithm (quadratic convergence; each iteration
    doubles the horizon of the underlying Riccati recursion). Returns
    ``(P, K)`` with the gain ``K = -(R + B' P B)^{-1} B' P A``. Raises
    ``errors.NumericalError`` when it does not reach the relative tolerance
    ``tol`` within ``max_iter`` doublings.
    """
    A, B, Q, R = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (A, B, Q, R))
    n, m = B.shape
    if A.shape != (n, n) or Q.shape != (n, n) or R.shape != (m, m):
        raise InputError(f"dare: shapes A {A.shape}, B {B.shape}, Q {Q.shape}, R {R.shape} do not fit")
    try:
        with np.errstate(over="raise", invalid="raise"):
            return _doubling(A, B, Q, R, tol, max_iter)
    except (np.linalg.LinAlgError, FloatingPointError) as err:
        raise NumericalError("singular", f"dare: the Riccati equation of these weights cannot be solved in double "
                                         f"precision ({err}); Q and R are too far apart") from None


def _doubling(A, B, Q, R, tol, max_iter):
    n = B.shape[0]
    Ak, Gk, Hk = A.copy(), B @ np.linalg.solve(R, B.T), Q.copy()
    eye = np.eye(n)
    for _ in range(max_iter):
        W = np.linalg.inv(eye + Gk @ Hk)
        H_new = Hk + Ak.T @ Hk @ W @ Ak
        Gk = Gk + Ak @ W @ Gk @ Ak.T
        Ak = Ak @ W @ Ak
        H_new = (H_new + H_new.T) / 2
        done = np.max(np.abs(H_new - Hk)) <= tol * max(1.0, np.max(np.abs(H_new)))
        Hk = H_new
        if done:
            BtP = B.T @ Hk
            return Hk, -np.linalg.solve(R + BtP @ B, BtP @ A)
    raise NumericalError("not_converged", f"dare: doubling did not converge in {max_iter} iterations")
