"""The optimal control problem of Tasks 1 and 2 solved independently by IPOPT.

The same discrete problem as ``newton.solve`` (same model, cost and initial
state), transcribed by multiple shooting: the states ``X (4, N)`` and inputs
``U (1, N-1)`` are all decision variables and the dynamics
``X[:, k+1] = f(X[:, k], U[k])`` are equality constraints. CasADi gives IPOPT
the exact Hessian of the Lagrangian. It is the reference against which the
tests and ``benchmarks/bench_newton.py`` check Newton's optimum.
"""

import time
from typing import NamedTuple

import casadi as ca
import numpy as np

import dynamics
from dynamics import DT, NX, PARAMETER_SETS


class IpoptResult(NamedTuple):
    """Outcome of ``solve_ipopt``."""

    x: np.ndarray  # (N, 4)
    u: np.ndarray  # (N-1,)
    cost: float
    status: str  # IPOPT's return status, e.g. "Solve_Succeeded"
    success: bool
    iterations: int
    solve_time_s: float  # IPOPT's own time, without building the problem
    build_time_s: float
    objective_history: tuple = ()  # J at each IPOPT iteration (with history=True)
    infeasibility_history: tuple = ()  # the largest dynamics defect at each iteration (with history=True)


def solve_ipopt(cost, x0, x_init, u_init, params=PARAMETER_SETS[1], dt=DT, method="euler", tol=1e-10,
                max_iter=500, print_level=0, history=False):
    """Solve ``min J`` s.t. the discrete dynamics with IPOPT (exact Hessian, MUMPS).

    ``cost`` is a ``cost.TrackingCost`` over ``N`` samples, ``x0 (4,)``, and
    ``x_init (N, 4)``, ``u_init (N-1,)`` the initial guess. Returns an
    ``IpoptResult``; a solver failure is reported in ``status`` and
    ``success``, never hidden.
    """
    t0 = time.perf_counter()
    N = cost.N
    step = dynamics.model(params, dt, method).step
    X = ca.MX.sym("X", NX, N)
    U = ca.MX.sym("U", 1, N - 1)
    dX = X - ca.DM(cost.x_ref.T)
    dU = U - ca.DM(cost.u_ref[:-1][None, :])
    J = (
        0.5 * ca.sum2(ca.sum1(dX[:, :-1] * ca.mtimes(ca.DM(cost.Q), dX[:, :-1])))
        + 0.5 * cost.R[0, 0] * ca.sumsqr(dU)
        + 0.5 * ca.bilin(ca.DM(cost.QT), dX[:, -1], dX[:, -1])
    )
    defects = step.map(N - 1)(X[:, :-1], U) - X[:, 1:]
    g = ca.vertcat(X[:, 0] - ca.DM(x0), ca.vec(defects))
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    opts = {
        "ipopt.tol": tol,
        "ipopt.max_iter": max_iter,
        "ipopt.print_level": print_level,
        "print_time": False,
        "ipopt.sb": "yes",
    }
    solver = ca.nlpsol("ocp", "ipopt", {"x": w, "f": J, "g": g}, opts)
    w0 = np.concatenate([np.asarray(x_init, dtype=float).ravel(), np.asarray(u_init, dtype=float)])
    t1 = time.perf_counter()
    sol = solver(x0=w0, lbg=0, ubg=0)
    t2 = time.perf_counter()
    stats = solver.stats()
    w_opt = np.asarray(sol["x"]).ravel()
    x = w_opt[: NX * N].reshape(N, NX)
    u = w_opt[NX * N :]
    return IpoptResult(
        x=x,
        u=u,
        cost=float(sol["f"]),
        status=stats["return_status"],
        success=bool(stats["success"]),
        iterations=int(stats["iter_count"]),
        solve_time_s=t2 - t1,
        build_time_s=t1 - t0,
        objective_history=tuple(stats["iterations"]["obj"]) if history else (),
        infeasibility_history=tuple(stats["iterations"]["inf_pr"]) if history else (),
    )


class WindowSolution(NamedTuple):
    """Outcome of ``WindowNLP.solve``."""

    x: np.ndarray  # (H+1, 4)
    u: np.ndarray  # (H,) the torques that act on the model
    status: str
    success: bool
    iterations: int
    solve_time_s: float


class WindowNLP:
    """One window of the non-linear MPC (``solvers.nmpc``) as an NLP for IPOPT, built once per horizon.

    ``minimize sum_i 1/2 |x_i - xr_i|_Q^2 + 1/2 R (u_i - ur_i)^2 + 1/2 |x_H - xr_H|_P^2`` subject to
    ``x_{i+1} = f(x_i, u_i)``, ``x_0`` given, ``lo <= u_i <= hi``, by multiple shooting with the exact
    Hessian: the independent reference of the NMPC in the tests and ``benchmarks/bench_nmpc.py``. The
    parameters of a solve are the initial state, the reference window, ``P`` and the bounds.
    """

    def __init__(self, model, horizon, Q, R, tol=1e-12, solver="ipopt", options=None):
        H = self.horizon = int(horizon)
        X, U = ca.MX.sym("X", NX, H + 1), ca.MX.sym("U", 1, H)
        x0, Xr, Ur, P = ca.MX.sym("x0", NX), ca.MX.sym("Xr", NX, H + 1), ca.MX.sym("Ur", 1, H), ca.MX.sym("P", NX, NX)
        dX, dU = X - Xr, U - Ur
        Q = ca.DM(np.asarray(Q, dtype=float))
        J = 0.5 * ca.sum2(ca.sum1(dX[:, :H] * (Q @ dX[:, :H]))) + 0.5 * float(R) * ca.sumsqr(dU) \
            + 0.5 * ca.bilin(P, dX[:, H], dX[:, H])
        g = ca.vertcat(X[:, 0] - x0, ca.vec(model.step.map(H)(X[:, :H], U) - X[:, 1:]))
        nlp = {"x": ca.vertcat(ca.vec(X), U.T), "f": J, "g": g, "p": ca.vertcat(x0, ca.vec(Xr), Ur.T, ca.vec(P))}
        opts = {"print_time": False}
        if solver == "ipopt":
            # bound_relax_factor 0: IPOPT's default moves the bounds by 1e-8 |bound| (1.5e-7 N m at 15 N m)
            opts.update({"ipopt.tol": tol, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": 500,
                         "ipopt.bound_relax_factor": 0.0})
        opts.update(options or {})
        self.solver = ca.nlpsol("window", solver, nlp, opts)
        self.n_g = g.shape[0]

    def solve(self, x0, x_ref, u_ref, P, lo, hi, guess=None):
        """The window from ``x0 (4,)`` with the reference ``x_ref (H+1, 4)``, ``u_ref (H,)``, the terminal weight
        ``P (4, 4)`` and the bounds ``lo``, ``hi`` (``(H,)`` or scalars) on ``u``; ``guess = (x (H+1, 4), u (H,))``
        (default: the reference). Returns ``WindowSolution``."""
        H = self.horizon
        x_ref, u_ref = np.asarray(x_ref, dtype=float), np.asarray(u_ref, dtype=float)
        gx, gu = (x_ref, u_ref) if guess is None else guess
        p = np.concatenate([x0, x_ref.ravel(), u_ref, np.asarray(P, dtype=float).T.ravel()])
        inf = np.full(NX * (H + 1), np.inf)
        lbx = np.concatenate([-inf, np.broadcast_to(lo, (H,))])
        ubx = np.concatenate([inf, np.broadcast_to(hi, (H,))])
        t0 = time.perf_counter()
        sol = self.solver(x0=np.concatenate([np.asarray(gx).ravel(), gu]), p=p, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
        elapsed = time.perf_counter() - t0
        stats = self.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        return WindowSolution(w[: NX * (H + 1)].reshape(H + 1, NX), w[NX * (H + 1) :], stats["return_status"],
                              bool(stats["success"]), int(stats.get("iter_count", -1)), elapsed)
