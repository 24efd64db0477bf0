"""Independent references that only the tests use: open-loop costates, one-off QP solves, the MPC's
decision for one step."""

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
