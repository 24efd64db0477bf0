"""Linear time-varying MPC on the error dynamics (Task 4, SPEC section 4).

At step ``t`` with the measured error ``dx0 = x_t - x_opt_t``, over the window
``tau = t .. t+H-1`` (``H`` the horizon)::

    minimize  sum_{i=0}^{H-1} 1/2 (dx_i' Q dx_i + R du_i^2) + 1/2 dx_H' QT dx_H
    subject to dx_{i+1} = A_{t+i} dx_i + B_{t+i} du_i,   dx_0 = dx0,
               u_min <= u_opt_{t+i} + du_i <= u_max,

and only ``du_0`` is applied. Past the end of the trajectory the window is
padded with the final equilibrium: its Jacobians and torque.

Form: condensed. Eliminating the states, ``dx_i = Phi_i dx0 + S_i dU``, leaves
a box-constrained QP in ``dU (H,)``::

    minimize 1/2 dU' Hq_t dU + (F_t dx0)' dU   s.t.  lb_t <= dU <= ub_t

``Hq_t``, ``F_t``, ``lb_t`` and ``ub_t`` depend only on the nominal
trajectory, so they are computed for every ``t`` before the loop, vectorized
over ``t``. The CasADi QP (``casadi.conic``, DAQP by default: a dual active-set
solver for dense QPs, about 10 us here) is built once per horizon, weights and
bounds; each step copies ``Hq_t``, ``g = F_t dx0`` and the bounds into the
solver's buffers and checks its status. On a failure (status or a solution
that is not finite or not within the bounds) the step applies the TV-LQR
correction clipped to the bounds and counts a fallback.
"""

from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import NX
from fastcall import Buffered
from ltv_solver_LQR import dare

SOLVERS = ("daqp", "qpoases", "osqp", "proxqp")
_OPTIONS = {
    "daqp": {"daqp": {"primal_tol": 1e-10}},
    "qpoases": {"printLevel": "none"},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True}},
    "proxqp": {},
}
BOUND_TOL = 1e-7  # [N m] a solution outside the bounds by more than this is a failure (the applied torque is clipped)
STATUS_OK, STATUS_SOLVER, STATUS_INVALID = 0, 1, 2


class Condensed(NamedTuple):
    """The condensed QPs of every step. ``T`` steps, horizon ``H``."""

    Hq: np.ndarray  # (T, H, H) Hessians
    F: np.ndarray  # (T, H, 4) linear terms: g = F dx0
    lb: np.ndarray  # (T, H) lower bounds on dU
    ub: np.ndarray  # (T, H) upper bounds on dU


def condense(A, B, u_nom, Q, R, QT, horizon, u_min, u_max, A_pad, B_pad, u_pad):
    """Condensed QP data of every window, vectorized over the start ``t``.

    ``A (T, 4, 4)``, ``B (T, 4, 1)``, ``u_nom (T,)`` along the trajectory;
    ``A_pad (4, 4)``, ``B_pad (4, 1)``, ``u_pad`` the final equilibrium that
    pads windows running past ``T``. Returns ``Condensed``.
    """
    T = A.shape[0]
    H = horizon
    A_ext = np.concatenate([A, np.broadcast_to(A_pad, (H, NX, NX))])
    B_ext = np.concatenate([B[:, :, 0], np.broadcast_to(B_pad[:, 0], (H, NX))])
    u_ext = np.concatenate([u_nom, np.full(H, u_pad)])
    S = np.zeros((T, NX, H))  # sensitivity of dx_i to dU
    Phi = np.broadcast_to(np.eye(NX), (T, NX, NX)).copy()  # sensitivity of dx_i to dx0
    Hq = np.broadcast_to(R * np.eye(H), (T, H, H)).copy()
    F = np.zeros((T, H, NX))
    for i in range(H):
        Ai = A_ext[i : i + T]
        S = Ai @ S
        S[:, :, i] += B_ext[i : i + T]
        Phi = Ai @ Phi
        W = QT if i == H - 1 else Q
        SW = S.transpose(0, 2, 1) @ W
        Hq += SW @ S
        F += SW @ Phi
    Hq = (Hq + Hq.transpose(0, 2, 1)) / 2
    windows = np.arange(T)[:, None] + np.arange(H)[None, :]
    return Condensed(Hq=Hq, F=F, lb=u_min - u_ext[windows], ub=u_max - u_ext[windows])


class LTVMPC:
    """Receding-horizon controller on the error dynamics; call it as ``mpc(t, dx) -> (u_t, status)``.

    Parameters
    ----------
    A, B : (T, 4, 4), (T, 4, 1) Jacobians along the nominal.
    u_nom : (T,) nominal torques [N m].
    Q : (4, 4); R : float; horizon : int >= 1.
    u_min, u_max : torque bounds [N m], ``u_min < u_max``.
    A_pad, B_pad, u_pad : the final equilibrium's Jacobians and torque.
    terminal : ``"Q"`` (QT = Q, default) or ``"dare"`` (the DARE solution at the final equilibrium).
    fallback_K : (T, 1, 4) TV-LQR gains used when the QP fails.
    solver : a CasADi conic plugin of ``SOLVERS``.
    solver_options : extra options for the plugin.
    """

    def __init__(self, A, B, u_nom, Q, R, horizon, u_min, u_max, A_pad, B_pad, u_pad, fallback_K,
                 terminal="Q", solver="daqp", solver_options=None):
        if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if not (np.isfinite(u_min) and np.isfinite(u_max)) or not u_min < u_max:
            raise ValueError(f"u_min must be below u_max (both finite), got u_min = {u_min!r}, u_max = {u_max!r}")
        if terminal not in ("Q", "dare"):
            raise ValueError(f"terminal must be 'Q' or 'dare', got {terminal!r}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if not (np.isfinite(R) and R > 0):
            raise ValueError(f"R must be positive, got {R!r}")
        Q = np.asarray(Q, dtype=float)
        self.horizon, self.u_min, self.u_max = int(horizon), float(u_min), float(u_max)
        self.A_pad, self.B_pad = np.asarray(A_pad, dtype=float), np.asarray(B_pad, dtype=float)
        self.QT = Q if terminal == "Q" else dare(A_pad, B_pad, Q, [[R]])[0]
        self.qp = condense(A, B, np.asarray(u_nom, dtype=float), Q, float(R), self.QT, self.horizon, u_min, u_max,
                           A_pad, B_pad, u_pad)
        self.fallback_K = np.asarray(fallback_K, dtype=float).reshape(-1, NX)
        self.u_nom = np.concatenate([np.asarray(u_nom, dtype=float), [u_pad]])
        self.fallbacks = 0
        H = self.horizon
        opts = dict(_OPTIONS[solver], error_on_fail=False)
        opts.update(solver_options or {})
        self.solver_name = solver
        self.solver = ca.conic("mpc_qp", solver, {"h": ca.Sparsity.dense(H, H), "a": ca.Sparsity(0, H)}, opts)
        self._qp = Buffered(self.solver)
        self._h, self._g = self._qp.input("h"), self._qp.input("g")
        self._lbx, self._ubx, self._x0 = self._qp.input("lbx"), self._qp.input("ubx"), self._qp.input("x0")
        self._dU = self._qp.output("x")

    def solve(self, t, dx):
        """The optimal correction sequence ``dU (H,)`` at step ``t`` and the QP status (0 = solved)."""
        qp = self.qp
        self._h[:] = qp.Hq[t].ravel()  # symmetric: row- and column-major agree
        self._g[:] = qp.F[t] @ dx
        self._lbx[:] = qp.lb[t]
        self._ubx[:] = qp.ub[t]
        # warm start from the previous solution, shifted by one step
        self._x0[:-1] = self._dU[1:]
        self._x0[-1] = 0.0
        code = self._qp.evaluate()
        dU = self._dU
        if code != 0 or not self._qp.stats()["success"]:
            return dU.copy(), STATUS_SOLVER
        if not np.all(np.isfinite(dU)) or np.any(dU < qp.lb[t] - BOUND_TOL) or np.any(dU > qp.ub[t] + BOUND_TOL):
            return dU.copy(), STATUS_INVALID
        return dU.copy(), STATUS_OK

    def __call__(self, t, dx):
        """The applied torque ``u_t`` and the QP status at step ``t`` for the error ``dx (4,)``.

        ``u_t = u_opt_t + du_0`` clipped to ``[u_min, u_max]`` (a clip of at
        most ``BOUND_TOL`` that removes rounding); on a failure the TV-LQR
        correction is clipped instead and a fallback is counted.
        """
        dU, status = self.solve(t, dx)
        if status == STATUS_OK:
            du = dU[0]
        else:
            self.fallbacks += 1
            self._dU[:] = 0.0  # do not warm start from a failed solution
            du = self.fallback_K[t] @ dx
        return min(max(self.u_nom[t] + du, self.u_min), self.u_max), status


def solve_condensed_qp(Hq, g, lb, ub, solver):
    """Solve one box QP ``min 1/2 x' Hq x + g' x, lb <= x <= ub`` with a CasADi conic plugin.

    A reference for tests: builds the solver anew. Returns ``(x, success)``.
    """
    n = len(g)
    qp = ca.conic("check_qp", solver, {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity(0, n)},
                  dict(_OPTIONS[solver], error_on_fail=False))
    sol = qp(h=Hq, g=g, lbx=lb, ubx=ub)
    return np.asarray(sol["x"]).ravel(), bool(qp.stats()["success"])
