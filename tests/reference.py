"""Independent references that only the tests use: open-loop costates, one-off QP solves, the MPC's
decision for one step, a dense KKT solve of an NMPC window."""

from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import NU, NX
from solver_MPC import BOUND_TOL, PATH_QP, PATH_UNCONSTRAINED, QP_OPTIONS, STATUS_OK


def costates(A, B, grads):
    """Open-loop costates ``lambda (N, 4)`` and the reduced gradient ``dJ/du (N-1,)``, by a plain loop.

    ``A (N-1, 4, 4)``, ``B (N-1, 4, 1)``, ``grads`` a ``cost.CostGradients``: ``lambda[N-1] = qT``,
    ``lambda[t] = q_t + A_t' lambda[t+1]``, ``dJ/du_t = r_t + B_t' lambda[t+1]``. On long horizons these
    grow like the open-loop dynamics and lose their accuracy (``newton``'s docstring).
    """
    steps = A.shape[0]
    lam = np.empty((steps + 1, NX))
    lam[-1] = grads.qT
    grad = np.empty(steps)
    for t in reversed(range(steps)):
        grad[t] = grads.r[t, 0] + B[t, :, 0] @ lam[t + 1]
        lam[t] = grads.q[t] + A[t].T @ lam[t + 1]
    return lam, grad


def reduced_gradient(model, cost, x, u):
    """Gradient ``dJ/du (N-1,)`` of the cost of the rollout of ``u`` from ``x[0]`` on ``model``."""
    x, u = cost.check_trajectory(x, u)
    A, B = model.sweep("jac")(x[:-1], u)
    return costates(A.reshape(-1, NX, NX), B.reshape(-1, NX, NU), cost.gradients(x, u))[1]


def solve_condensed_qp(Hq, g, lb, ub, solver):
    """One box QP ``min 1/2 x' Hq x + g' x, lb <= x <= ub`` by a CasADi conic plugin built anew:
    ``(x, success)``."""
    n = len(g)
    qp = ca.conic("check_qp", solver, {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity(0, n)},
                  dict(QP_OPTIONS[solver], error_on_fail=False))
    sol = qp(h=Hq, g=g, lbx=lb, ubx=ub)
    return np.asarray(sol["x"]).ravel(), bool(qp.stats()["success"])


def mpc_decision(mpc, t, dx, shift=0.0):
    """The optimal correction sequence ``dU (H,)`` of the MPC's step ``t``, its status and its path: the
    unconstrained minimizer when it satisfies the (shifted) bounds, else the QP's solution."""
    dU = mpc.G[t] @ dx
    if np.all(dU >= mpc.lb[t] - BOUND_TOL + shift) and np.all(dU <= mpc.ub[t] + BOUND_TOL + shift):
        return dU, STATUS_OK, PATH_UNCONSTRAINED
    dU, status = mpc.solve_qp(t, dx, shift)
    return dU, status, PATH_QP


class DenseWindow(NamedTuple):
    """The solution of a window's equality-constrained QP by one dense KKT solve."""

    dx: np.ndarray  # (H+1, 4)
    du: np.ndarray  # (H,)
    lam: np.ndarray  # (H, 4) the multipliers of the dynamics lam_1 .. lam_H (L = J + lam' (f - x+))
    hessian: np.ndarray  # (H, H) the reduced Hessian in du (the condensed QP's)


def window_kkt(A, B, c, W, P, x_bar, u_bar, x_ref, u_ref, Q, R, dx0):
    """The window QP around ``(x_bar (H+1, 4), u_bar (H,))`` with the stage Hessians ``W (H, 21)``
    (``[Q_i, S_i, R_i]``) and the cost's gradients, the dynamics ``dx_{i+1} = A_i dx_i + B_i du_i + c_i`` and
    ``dx_0 = dx0``, without bounds: one dense KKT solve in all the states and inputs (numpy).
    Returns ``DenseWindow``."""
    H = len(u_bar)
    nx, n = NX * (H + 1), NX * (H + 1) + H
    Hd, f = np.zeros((n, n)), np.zeros(n)
    for i in range(H):
        xs, ui = slice(NX * i, NX * (i + 1)), nx + i
        Qi, Si, Ri = W[i, : NX * NX].reshape(NX, NX), W[i, NX * NX : NX * NX + NX], W[i, -1]
        Hd[xs, xs], Hd[ui, xs], Hd[xs, ui], Hd[ui, ui] = Qi, Si, Si, Ri
        f[xs], f[ui] = Q @ (x_bar[i] - x_ref[i]), R * (u_bar[i] - u_ref[i])
    last = slice(NX * H, nx)
    Hd[last, last], f[last] = P, P @ (x_bar[H] - x_ref[H])
    C, d = np.zeros((nx, n)), np.zeros(nx)
    C[:NX, :NX], d[:NX] = np.eye(NX), dx0
    for i in range(H):
        rows = slice(NX * (i + 1), NX * (i + 2))
        C[rows, NX * (i + 1) : NX * (i + 2)] = np.eye(NX)
        C[rows, NX * i : NX * (i + 1)] = -A[i]
        C[rows, nx + i] = -B[i]
        d[rows] = c[i]
    kkt = np.block([[Hd, C.T], [C, np.zeros((nx, nx))]])
    sol = np.linalg.solve(kkt, np.concatenate([-f, d]))
    # condensed: dx = G du + const with G the response of the states to du
    G = np.linalg.solve(C[:, :nx], -C[:, nx:])
    T = np.vstack([G, np.eye(H)])
    return DenseWindow(sol[:nx].reshape(H + 1, NX), sol[nx:n], -sol[n + NX :].reshape(H, NX), T.T @ Hd @ T)


def box_lqr_pass(n, horizon):
    """One pass of the box-constrained LQR as one CasADi function of the whole window (a ``mapaccum`` of
    ``horizon`` stages each way, as the pass was first written): the reference of ``ltv_solver_LQR.BoxPass``'s
    chunked scans, with its inputs and outputs."""
    from flexlink.base.scan import reversed_columns
    from ltv_solver_LQR import _box_backward, _box_forward, box_layouts

    H, L = horizon, box_layouts(n)
    lin, W, g = ca.MX.sym("lin", L.lin.size, H), ca.MX.sym("W", L.weights.size, H), ca.MX.sym("g", L.grad.size, H)
    V_end, x0 = ca.MX.sym("V_end", L.value.size), ca.MX.sym("x0", n)
    lo, hi, alo, ahi = (ca.MX.sym(k, 1, H) for k in ("lo", "hi", "active_lo", "active_hi"))
    Vs, policy = _box_backward(n).mapaccum(H)(V_end, *(reversed_columns(a) for a in (lin, W, g, lo, hi, alo, ahi)))
    V_next = ca.horzcat(reversed_columns(Vs)[:, 1:], V_end)  # V_1 .. V_H (Vs holds V_{H-1} .. V_0)
    X, u, mu, lam, nlo, nhi, changed, res = _box_forward(n).mapaccum(H)(x0, lin, W, g, reversed_columns(policy),
                                                                        V_next, lo, hi, alo, ahi)
    names = ["lin", "W", "g", "V_end", "x0", "lo", "hi", "active_lo", "active_hi"]
    return ca.Function(f"box_lqr_pass_{n}_{H}", [lin, W, g, V_end, x0, lo, hi, alo, ahi],
                       [ca.horzcat(x0, X), u, mu, lam, nlo, nhi, ca.sum2(changed), ca.mmax(res)], names,
                       ["x", "u", "mu", "lam", "next_lo", "next_hi", "changed", "kkt"])
