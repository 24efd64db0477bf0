"""Non-linear MPC by real-time iteration (SQP-RTI) of the LTV MPC's window problem (docs/model.md,
"Non-linear MPC by real-time iteration").

At step ``t``, with the measured state ``x_t = x_opt_t + dx`` and the input disturbance estimate ``s``
(``shift``, 0 without the offset-free filter), over the window ``i = 0 .. H-1`` (times ``t+i``)::

    minimize   sum_i 1/2 |x_i - xr_{t+i}|_Q^2 + 1/2 R (u_i - ur_{t+i})^2 + 1/2 |x_H - xr_{t+H}|_{P_t}^2
    subject to x_{i+1} = f(x_i, u_i),   x_0 = x_t,   u_min <= u_i - s <= u_max,

on the non-linear discrete model ``f`` of the run, with the LTV MPC's weights, bounds and terminal
weights ``P_t`` (``solver_MPC.terminal_weights``). ``u_i`` is the torque that acts on the model; the
commanded torque is ``u_0 - s``. The reference ``(xr, ur)`` is the nominal, continued past its end by
the rollout of the final equilibrium's torque.

Notation: a window's trajectory is ``Z = [X, U]``, ``X (H+1, 4)`` flattened row-major and ``U (H,)``
(``nz = 4 (H+1) + H`` numbers). One step of the real-time iteration, around the linearization point
``Zbar`` (the previous solution, shifted by one step)::

    preparation (before x_t is known): shift, linearize (A_i, B_i, c_i = f(xbar_i, ubar_i) - xbar_{i+1}),
        the affine LQR of the deviations (backward, ``ltv_solver_LQR.riccati_stage``), and its closed
        loop rolled forward as an affine map of the initial deviation:  dZ = M [dx0; 1];
    feedback (once x_t is known): dx0 = x_t - xbar_0 (the initial-value embedding); dZ = M [dx0; 1] is
        the QP's solution when it satisfies every bound (the fast path); otherwise the condensed QP
        (Hessian ``Hc``, gradient ``-Hc dU*``) goes to DAQP through ``casadi.conic``, and its solution is
        checked by the box QP's optimality residual.

The whole preparation is one compiled CasADi function (``kernels``), the QP path another
(``qp_path_function``); a step in Python is a handful of numpy calls on preallocated buffers. The
real-time iteration uses the Gauss-Newton Hessian (the cost's). ``sqp_iterations > 1`` solves the QP
again at the new iterate (no shift), with the exact Hessian of the Lagrangian and the last QP's
multipliers (Gauss-Newton where that QP would not be convex), until the applied torque moves by at most
``SQP_TOL`` or the iterations run out; the first QP of a step starts from the step before's multipliers.
``windows_converged`` counts the steps whose whole window iterate also moved by at most ``SQP_TOL``.

The controller ``nmpc(t, dx, shift) -> (u, status)`` runs one closed loop (``dx (4,)``) or a batch
(``dx (n, 4)``), each loop with its own previous solution; ``keep(mask)`` drops loops of a batch.
"""

import functools
import time
from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import NX
from flexlink.base.fastcall import Buffered, Sweep, compiled, flat, mat
from ltv_solver_LQR import riccati_stage
from solver_MPC import (
    BOUND_TOL,
    BYTES_PER_DOUBLE,
    PATH_QP,
    PATH_UNCONSTRAINED,
    QP_OPTIONS,
    STATUS_INVALID,
    STATUS_OK,
    STATUS_SOLVER,
)

KINDS = ("ltv", "nonlinear")  # the MPCs of Task 4: solver_MPC.LTVMPC and this module's NonlinearMPC
SQP_ITERATIONS = 1  # one QP a step: the real-time iteration
SQP_TOL = 1e-6  # converged SQP: stop when the applied torque moves by at most this [N m]
BATCH_CHUNKS = (64, 8)  # loops per call of the compiled batch kernels: blocks of 64, the rest by 8 ...
BATCH_PAD = 16  # ... unless a 64-block padded by at most this many loops does it in one call
LIN = NX * NX + 2 * NX  # numbers per stage of the linearization: A (16), B (4), c (4)
WEIGHTS = NX * NX + 3  # Q (16), R, u_min, u_max


def _ref_size(H):
    """Numbers of a window's reference row: xr (H+1, 4), ur (H,), P (16), the tail gain (4), the shift flag."""
    return NX * (H + 1) + H + NX * NX + NX + 1


def memory_estimate(steps, horizon):
    """Bytes of the NMPC's precomputed data for ``steps`` windows of ``horizon``: one reference row per
    step (``5 H + 25`` doubles) and the nominal's extension."""
    return BYTES_PER_DOUBLE * (steps * (_ref_size(horizon) + NX * NX) + horizon * (NX + 1))


# --------------------------------------------------------------------------
# Stage functions (SX) and the compiled window kernels (MX with maps).
# --------------------------------------------------------------------------


def _backward_stage(model, exact=False):
    """One stage of the window's backward sweep: the linearization and the affine LQR's Riccati step.

    ``(Pp = [P (16), p (4)]_{i+1}, [xbar_i, ubar_i, xbar_{i+1}, xr_i, ur_i] (14), w) -> (Pp_i,
    [A (16), B (4), c (4), K (4), sigma])``: ``A, B`` the step's Jacobians at ``(xbar_i, ubar_i)``, ``c`` its
    defect, ``q = Q (xbar_i - xr_i)``, ``r = R (ubar_i - ur_i)``, and ``ltv_solver_LQR.riccati_stage`` with
    the cost's Hessians (Gauss-Newton). With ``exact``, a last input ``lam_{i+1} (4)``: the stage Hessian is
    that of the Lagrangian, ``blkdiag(Q, R) + hess(lam' f)``, and two more outputs, that Hessian as
    ``W = [Q_i (16), S_i (4), R_i]`` and the stage's ``Huu``.
    """
    Pp, z, w = ca.SX.sym("Pp", NX * NX + NX), ca.SX.sym("z", 3 * NX + 2), ca.SX.sym("w", WEIGHTS)
    x, u, x_next, xr, ur = z[:NX], z[NX], z[NX + 1 : 2 * NX + 1], z[2 * NX + 1 : 3 * NX + 1], z[-1]
    Q, R = mat(w[: NX * NX], NX, NX), w[NX * NX]
    A_flat, B = model.jac(x, u)
    A = mat(A_flat, NX, NX)
    c = model.step(x, u) - x_next
    inputs, Qi, Si, Ri = [Pp, z, w], Q, ca.SX.zeros(1, NX), R
    if exact:
        lam = ca.SX.sym("lam", NX)
        inputs.append(lam)
        Hm = mat(model.hess(x, u, lam), NX + 1, NX + 1)
        Qi, Si, Ri = Q + Hm[:NX, :NX], Hm[NX, :NX], R + Hm[NX, NX]
    K, sigma, Huu, P, p = riccati_stage(mat(Pp[: NX * NX], NX, NX), Pp[NX * NX :], A, B, Qi, Ri, Si,
                                        Q @ (x - xr), R * (u - ur), c)
    outputs = [ca.vertcat(flat((P + P.T) / 2), p), ca.vertcat(A_flat, B, c, K.T, sigma)]
    if exact:
        outputs += [ca.vertcat(flat(Qi), Si.T, Ri), Huu]
    # the step, its Jacobians and its Hessian share most of their terms: each is computed once
    return ca.Function("nmpc_backward_exact" if exact else "nmpc_backward", inputs, ca.cse(outputs))


def _policy_stage():
    """The closed loop of the window's LQR policy as an affine map of ``[dx0; 1]``.

    ``(T (4 x 5) row-major, [A, B, c, K, sigma]) -> (T_next, urow (5))`` with ``dx_i = T_i [dx0; 1]``,
    ``du_i = K T_i [dx0; 1] + sigma``, ``dx_{i+1} = A dx_i + B du_i + c``.
    """
    T, d = ca.SX.sym("T", NX * (NX + 1)), ca.SX.sym("d", LIN + NX + 1)
    A, B, c = mat(d[: NX * NX], NX, NX), d[NX * NX : NX * NX + NX], d[NX * NX + NX : LIN]
    K, sigma = d[LIN : LIN + NX].T, d[-1]
    Tm = mat(T, NX, NX + 1)
    unit = ca.DM.zeros(1, NX + 1)
    unit[NX] = 1
    urow = K @ Tm + sigma * unit
    T_next = A @ Tm + B @ urow + c @ unit
    return ca.Function("nmpc_policy", [T, d], [flat(T_next), urow.T])


def _reverse(M):
    return M[:, list(range(M.shape[1] - 1, -1, -1))]


class _Window(NamedTuple):
    """The symbols of a window kernel's inputs, split into their parts (CasADi column-major: columns are
    stages)."""

    X: ca.MX  # (4, H+1)
    U: ca.MX  # (1, H)
    Xr: ca.MX  # (4, H+1)
    Ur: ca.MX  # (1, H)
    P: ca.MX  # (4, 4) terminal weight
    K: ca.MX  # (1, 4) the tail's gain
    flag: ca.MX  # 1: shift Z first; 0: linearize at Z itself
    Q: ca.MX  # (4, 4)
    R: ca.MX
    u_min: ca.MX
    u_max: ca.MX


def _split(H, Z, ref, w):
    nx = NX * (H + 1)
    X, U = ca.reshape(Z[:nx], NX, H + 1), Z[nx:].T
    o = nx + H
    Xr, Ur = ca.reshape(ref[:nx], NX, H + 1), ref[nx:o].T
    P, K, flag = mat(ref[o : o + NX * NX], NX, NX), ref[o + NX * NX : o + NX * NX + NX].T, ref[-1]
    return _Window(X, U, Xr, Ur, P, K, flag, mat(w[: NX * NX], NX, NX), w[NX * NX], w[NX * NX + 1], w[NX * NX + 2])


def _shifted(win, step):
    """The linearization point: ``Z`` shifted by one step (``flag = 1``), its tail the tail gain's move
    from the last state, or ``Z`` itself (``flag = 0``)."""
    H = win.U.shape[1]
    x_last = win.X[:, H]
    u_tail = win.Ur[H - 1] + win.K @ (x_last - win.Xr[:, H - 1])
    Xs = ca.horzcat(win.X[:, 1:], step(x_last, u_tail))
    Us = ca.horzcat(win.U[:, 1:], u_tail)
    return win.flag * Xs + (1 - win.flag) * win.X, win.flag * Us + (1 - win.flag) * win.U


def _prepare_function(model, H, exact=False):
    """The preparation of one window as one CasADi function (see the module docstring).

    Inputs ``Z (nz)``, ``ref`` (``_ref_size(H)``), ``w (19)``; outputs ``Zbar (nz)`` the linearization point,
    ``M`` the affine map ``dZ = M [dx0; 1]`` as ``(4 (H+1) + 2 H, 5)`` row-major (the last ``H`` rows are
    ``-dU``, for the bounds test), ``b (2H)`` the bounds of ``[dU; -dU]`` (with ``BOUND_TOL``), ``e0 (4)``
    ``xbar_0 - xr_0``, ``lin (H, 24)`` the stages' ``A, B, c``. The stages are unrolled (``H`` calls of each
    stage function), so that the weights reach every stage without copies. With ``exact`` (an SQP
    iteration at the same step, ``flag = 0``): the input ``lam (H, 4)``, the multipliers of the dynamics
    (``lam_{i+1}`` for stage ``i``), and the outputs ``W (H, 21)`` the stages' Hessians and ``huu`` the
    smallest ``Huu`` of the window (positive: the window's QP is convex).
    """
    Z, ref, w = ca.MX.sym("Z", NX * (H + 1) + H), ca.MX.sym("ref", _ref_size(H)), ca.MX.sym("w", WEIGHTS)
    lam = ca.MX.sym("lam", NX * H)
    win = _split(H, Z, ref, w)
    X, U = _shifted(win, model.step)
    backward, policy = _backward_stage(model, exact), _policy_stage()
    Pp = ca.vertcat(flat(win.P), win.P @ (X[:, H] - win.Xr[:, H]))
    stages, extra = [None] * H, [None] * H
    for i in reversed(range(H)):
        args = [Pp, ca.vertcat(X[:, i], U[i], X[:, i + 1], win.Xr[:, i], win.Ur[i]), w]
        Pp, stages[i], *extra[i] = backward(*args, lam[NX * i : NX * (i + 1)]) if exact else backward(*args)
    T0 = ca.horzcat(ca.DM.eye(NX), ca.DM.zeros(NX, 1))
    T, rows, urows = flat(T0), [T0.T], []
    for i in range(H):
        T, urow = policy(T, stages[i])
        rows.append(ca.reshape(T, NX + 1, NX))
        urows.append(urow)
    urows = ca.horzcat(*urows)
    M = ca.horzcat(*rows, urows, -urows)
    b = ca.vertcat(win.u_max - U.T, U.T - win.u_min) + BOUND_TOL
    lin = ca.vertcat(*[st[:LIN] for st in stages])
    outputs = [ca.vertcat(ca.vec(X), U.T), ca.vec(M), b, X[:, 0] - win.Xr[:, 0], lin]
    names_in, names_out = ["Z", "ref", "w"], ["Zbar", "M", "b", "e0", "lin"]
    if exact:
        outputs += [ca.vertcat(*[e[0] for e in extra]), ca.mmin(ca.vertcat(*[e[1] for e in extra]))]
        names_in, names_out = names_in + ["lam"], names_out + ["W", "huu"]
    name = f"nmpc_prepare_exact_{H}" if exact else f"nmpc_prepare_{H}"
    return ca.Function(name, [Z, ref, w] + ([lam] if exact else []), [ca.densify(o) for o in outputs], names_in,
                       names_out)


STAGE_HESSIAN = NX * NX + NX + 1  # a stage's Hessian W = [Q_i (16), S_i (4), R_i]


def _lyapunov_stage():
    """``(V_{j+1} (16), [A, B, W_j]) -> (V_j = Q_j + A' V_{j+1} A, [a_j = A' V_{j+1} B + S_j', d_j = R_j +
    B' V_{j+1} B])`` (backward)."""
    V, d = ca.SX.sym("V", NX * NX), ca.SX.sym("d", NX * NX + NX + STAGE_HESSIAN)
    Vm, A, B = mat(V, NX, NX), mat(d[: NX * NX], NX, NX), d[NX * NX : NX * NX + NX]
    o = NX * NX + NX
    Qj, Sj, Rj = mat(d[o : o + NX * NX], NX, NX), d[o + NX * NX : o + NX * NX + NX], d[-1]
    VB = Vm @ B
    return ca.Function("nmpc_lyapunov", [V, d], [flat(Qj + A.T @ Vm @ A), ca.vertcat(A.T @ VB + Sj, Rj + B.T @ VB)])


def _condense_stage(H):
    """``(S_j (4 x H), [A, B, a_j, d_j, e_j]) -> (S_{j+1} = A S_j + B e_j', row_j = a_j' S_j + d_j e_j')``:
    ``S_j`` is the response of ``dx_j`` to ``dU`` (zero in the columns ``k >= j``), ``row_j`` row ``j`` of the
    condensed Hessian up to its diagonal."""
    S, d = ca.SX.sym("S", NX * H), ca.SX.sym("d", NX * NX + 2 * NX + 1 + H)
    A, B, aj = mat(d[: NX * NX], NX, NX), d[NX * NX : NX * NX + NX], d[NX * NX + NX : NX * NX + 2 * NX]
    dj, e = d[NX * NX + 2 * NX], d[NX * NX + 2 * NX + 1 :]
    Sm = ca.reshape(S, NX, H)
    return ca.Function("nmpc_condense", [S, d], [ca.vec(A @ Sm + B @ e.T), (aj.T @ Sm).T + dj * e])


def _condense_function(H):
    """What DAQP needs of a window's condensed QP ``min 1/2 dU' Hc dU + g' dU, lo <= dU <= hi``.

    Inputs ``lin``, ``W (H, 21)`` the stages' Hessians, ``ref`` (its ``P``), ``w``, ``Zbar``, ``dU_free`` (the
    unconstrained minimizer, from the affine map) and ``s`` (the shift); outputs ``Hc (H, H)``:
    ``Hc_jj = R_j + B_j' V_{j+1} B_j`` and ``Hc_jk = (B_j' V_{j+1} A_j + S_j) A_{j-1} ... A_{k+1} B_k``
    (``j > k``), with ``V_H = P``, ``V_j = Q_j + A_j' V_{j+1} A_j`` (O(H^2) numbers, never the states'
    sensitivities of every stage); ``g = -Hc dU_free``; ``lo, hi = u_min + s - Ubar, u_max + s - Ubar``.
    """
    lin, W, ref, w = (ca.MX.sym("lin", LIN * H), ca.MX.sym("W", STAGE_HESSIAN * H), ca.MX.sym("ref", _ref_size(H)),
                      ca.MX.sym("w", WEIGHTS))
    Zbar, dU, s = ca.MX.sym("Zbar", NX * (H + 1) + H), ca.MX.sym("dU_free", H), ca.MX.sym("s")
    win = _split(H, Zbar, ref, w)
    stages = ca.reshape(lin, LIN, H)
    A, B = stages[: NX * NX, :], stages[NX * NX : NX * NX + NX, :]
    _, ad = _lyapunov_stage().mapaccum(H)(flat(win.P), _reverse(ca.vertcat(A, B, ca.reshape(W, STAGE_HESSIAN, H))))
    _, rows = _condense_stage(H).mapaccum(H)(ca.DM.zeros(NX * H), ca.vertcat(A, B, _reverse(ad), ca.DM.eye(H)))
    L = rows.T  # lower triangle with the diagonal, row j = stage j
    Hc = L + L.T - ca.diag(ca.diag(L))
    outputs = [ca.vec(Hc), -Hc @ dU, win.u_min + s - win.U.T, win.u_max + s - win.U.T]
    return ca.Function(f"nmpc_condense_{H}", [lin, W, ref, w, Zbar, dU, s], [ca.densify(o) for o in outputs],
                       ["lin", "W", "ref", "w", "Zbar", "dU_free", "s"], ["Hc", "g", "lo", "hi"])


def _costate_function(H):
    """The QP's multipliers of the dynamics at its solution, ``lam (H, 4) = lam_1 .. lam_H``, for the next
    SQP iteration's Hessian: ``lam_H = P (x_H - xr_H)``, ``lam_i = Q (xbar_i - xr_i) + Q_i dx_i + S_i' du_i +
    A_i' lam_{i+1}`` (stationarity of the QP in ``dx_i``), ``x = xbar + dx``. Inputs ``lin``, ``W``, ``ref``, ``w``,
    ``Zbar``, ``dZ`` (the QP's solution)."""
    lin, W, ref, w = (ca.MX.sym("lin", LIN * H), ca.MX.sym("W", STAGE_HESSIAN * H), ca.MX.sym("ref", _ref_size(H)),
                      ca.MX.sym("w", WEIGHTS))
    Zbar, dZ = ca.MX.sym("Zbar", NX * (H + 1) + H), ca.MX.sym("dZ", NX * (H + 1) + H)
    win, step = _split(H, Zbar, ref, w), _split(H, dZ, ref, w)
    lam = [None] * (H + 1)
    lam[H] = win.P @ (win.X[:, H] + step.X[:, H] - win.Xr[:, H])
    for i in reversed(range(1, H)):
        A, Wi = mat(lin[LIN * i : LIN * i + NX * NX], NX, NX), W[STAGE_HESSIAN * i : STAGE_HESSIAN * (i + 1)]
        Qi, Si = mat(Wi[: NX * NX], NX, NX), Wi[NX * NX : NX * NX + NX]
        lam[i] = win.Q @ (win.X[:, i] - win.Xr[:, i]) + Qi @ step.X[:, i] + Si * step.U[i] + A.T @ lam[i + 1]
    return ca.Function(f"nmpc_costates_{H}", [lin, W, ref, w, Zbar, dZ], [ca.densify(ca.vertcat(*lam[1:]))],
                       ["lin", "W", "ref", "w", "Zbar", "dZ"], ["lam"])


def _rollout_function(H):
    """``(lin, dx0 (4), dU (H)) -> dX (4 (H+1))``: the linearized dynamics ``dx_{i+1} = A dx_i + B du_i + c``."""
    x, d = ca.SX.sym("x", NX), ca.SX.sym("d", LIN + 1)
    step = ca.Function("nmpc_linear_step", [x, d], [mat(d[: NX * NX], NX, NX) @ x + d[NX * NX : NX * NX + NX]
                                                    * d[-1] + d[NX * NX + NX : LIN]])
    lin, dx0, dU = ca.MX.sym("lin", LIN * H), ca.MX.sym("dx0", NX), ca.MX.sym("dU", H)
    xs = step.mapaccum(H)(dx0, ca.vertcat(ca.reshape(lin, LIN, H), dU.T))
    return ca.Function(f"nmpc_rollout_{H}", [lin, dx0, dU], [ca.densify(ca.vertcat(dx0, ca.vec(xs)))],
                       ["lin", "dx0", "dU"],
                       ["dX"])


def qp_path_function(compiled_kernels, qp, H):
    """The feedback's QP path as one function: the condensed QP (``compiled_kernels.condense``), its
    solution by the conic solver ``qp``, the states by the linearized dynamics (``rollout``), and its
    optimality certificate. Inputs those of the condensing kernel and ``dx0``; outputs ``dX (4 (H+1))``,
    ``dU (H)`` and ``kkt``, the largest of the bounds' violation and the box QP's natural residual
    ``|dU - clip(dU - (Hc dU + g) / diag(Hc), lo, hi)|`` [N m], which is 0 exactly at the QP's solution (a
    check of the solution that does not rely on the solver's own report)."""
    cond, roll = compiled_kernels.condense, compiled_kernels.rollout
    args = [ca.MX.sym(cond.name_in(i), cond.sparsity_in(i)) for i in range(cond.n_in())]
    dx0 = ca.MX.sym("dx0", NX)
    Hc, g, lo, hi = cond(*args)
    Hm = ca.reshape(Hc, H, H)
    dU = qp(h=Hm, g=g, lbx=lo, ubx=hi, x0=ca.DM.zeros(H))["x"]
    step = dU - ca.fmin(ca.fmax(dU - (Hm @ dU + g) / ca.diag(Hm), lo), hi)
    kkt = ca.fmax(ca.mmax(ca.fabs(step)), ca.mmax(ca.fmax(lo - dU, dU - hi)))
    names = [cond.name_in(i) for i in range(cond.n_in())]
    return ca.Function(f"nmpc_qp_path_{H}", args + [dx0], [roll(args[0], dx0, dU), dU, kkt], names + ["dx0"],
                       ["dX", "dU", "kkt"])


class Kernels(NamedTuple):
    """The window functions of one model and horizon (CasADi, not yet compiled)."""

    prepare: ca.Function  # Gauss-Newton: the real-time iteration's preparation
    prepare_exact: ca.Function  # the exact Hessian of the Lagrangian: SQP iterations after the first
    condense: ca.Function
    rollout: ca.Function
    costates: ca.Function


@functools.lru_cache(maxsize=16)
def kernels(model, horizon):
    """The ``Kernels`` of ``model`` (a ``dynamics.Model``) for windows of ``horizon`` steps, built once."""
    H = horizon
    return Kernels(_prepare_function(model, H), _prepare_function(model, H, exact=True), _condense_function(H),
                   _rollout_function(H), _costate_function(H))


@functools.lru_cache(maxsize=16)
def _compiled(model, horizon):
    k = kernels(model, horizon)
    return Kernels(*(compiled(f) for f in k))


# --------------------------------------------------------------------------
# The controller.
# --------------------------------------------------------------------------


def extended_nominal(model, x_nom, u_nom, u_pad, horizon):
    """The nominal ``x (steps+1+H, 4)``, ``u (steps+H,)`` continued past its end by ``H`` steps of the
    final equilibrium's torque ``u_pad`` from its last state (a rollout, so the nominal stays a solution)."""
    x = [np.asarray(x_nom, dtype=float)]
    last = x[0][-1]
    step = Buffered(model.step)
    for _ in range(horizon):
        (last,) = step(last, u_pad)
        x.append(last[None])
    return np.concatenate(x), np.concatenate([np.asarray(u_nom, dtype=float), np.full(horizon, float(u_pad))])


def reference_rows(x_ext, u_ext, terminal_weights, tail_gains, horizon):
    """One reference row per window ``t`` (``_ref_size(H)`` numbers): ``x_ext[t:t+H+1]``, ``u_ext[t:t+H]``,
    ``P_t``, the tail gain of step ``t+H-1`` and the shift flag 1."""
    H, steps = horizon, terminal_weights.shape[0]
    win_x = np.lib.stride_tricks.sliding_window_view(x_ext[: steps + H], H + 1, axis=0)[:steps]  # (steps, 4, H+1)
    win_u = np.lib.stride_tricks.sliding_window_view(u_ext[: steps + H - 1], H)[:steps]
    return np.ascontiguousarray(np.concatenate([
        win_x.transpose(0, 2, 1).reshape(steps, -1), win_u, terminal_weights.reshape(steps, -1),
        tail_gains[H - 1 : H - 1 + steps], np.ones((steps, 1))], axis=1))


class WindowQP(NamedTuple):
    """One prepared window (``NonlinearMPC.prepare_window``): its linearization point, stages and reference."""

    t: int
    x_bar: np.ndarray  # (H+1, 4)
    u_bar: np.ndarray  # (H,)
    A: np.ndarray  # (H, 4, 4)
    B: np.ndarray  # (H, 4)
    c: np.ndarray  # (H, 4) the defects f(xbar_i, ubar_i) - xbar_{i+1}
    W: np.ndarray  # (H, 21) the stages' Hessians [Q_i (16), S_i (4), R_i]
    x_ref: np.ndarray  # (H+1, 4)
    u_ref: np.ndarray  # (H,)
    P: np.ndarray  # (4, 4) the terminal weight


class WindowMove(NamedTuple):
    """The solution of a prepared window's QP for one measured error (``NonlinearMPC.solve_window``)."""

    dx: np.ndarray  # (H+1, 4) the states' increments (dx[0] embeds the measurement)
    du: np.ndarray  # (H,) the torques' increments
    lam: np.ndarray  # (H, 4) the multipliers of the dynamics, lam_1 .. lam_H
    path: int
    status: int


class _Prepared(NamedTuple):
    """A preparation kernel's output buffers (one loop), or one loop's rows of a batch's: what the feedback reads."""

    zbar: np.ndarray  # (nz) the linearization point
    M: np.ndarray  # (4 (H+1) + 2 H, 5) the affine map of the initial deviation
    b: np.ndarray  # (2H) the bounds of [dU; -dU]
    e0: np.ndarray  # (4)
    lin: np.ndarray  # (24 H)
    W: np.ndarray  # (21 H) the stages' Hessians of the QP


class _QPBuffers(NamedTuple):
    """The inputs and outputs of the QP path (``qp_path_function``) on their buffers."""

    lin: np.ndarray
    W: np.ndarray
    ref: np.ndarray
    zbar: np.ndarray
    du: np.ndarray  # the unconstrained minimizer
    s: np.ndarray  # (1,) the shift
    dx0: np.ndarray
    dX: np.ndarray  # the states' increments
    dU: np.ndarray  # the QP's solution
    kkt: np.ndarray  # (1,) its optimality residual


class _Solved(NamedTuple):
    """What a step's QPs left: whose buffers hold the last linearization point, how the step was solved."""

    prep: _Prepared
    path: int  # PATH_QP if any QP of the step needed the conic solver
    status: int  # the worst status of its QPs
    iterations: int  # QPs of the step
    lam_next: np.ndarray = None  # SQP: the last QP's multipliers shifted by one stage, for the next step
    prep_s: float = 0.0  # SQP: the time of the preparation before the measurement [s]


HUU_FLOOR = 1e-9  # an exact-Hessian SQP iteration needs every Huu of its window above this (a convex QP)
KKT_TOL = 1e-8  # [N m] a QP solution whose optimality residual (qp_path_function) is above this is a failure
# the plugins' options on top of solver_MPC.QP_OPTIONS: ProxQP's default accuracy (1e-5) fails KKT_TOL
QP_ACCURACY = {"proxqp": {"proxqp": {"eps_abs": 1e-11, "eps_rel": 0.0}}}


class NonlinearMPC:
    """The real-time iteration of the module docstring: ``nmpc(t, dx, shift) -> (u_t, status)``.

    Parameters
    ----------
    model : dynamics.Model, the model the windows predict with (the nominal's).
    x_nom, u_nom : (steps+1, 4), (steps,) the nominal.
    Q : (4, 4); R : float; horizon : int >= 1; u_min, u_max : torque bounds [N m].
    terminal_weights : (steps, 4, 4) the terminal weight of each window (``solver_MPC.terminal_weights``).
    gains : (steps, 1, 4) the TV-LQR gains with these weights; ``gain_end (1, 4)`` the DARE gain at the
        final equilibrium: the move appended to a shifted window (``u = ur + K (x - xr)``).
    u_pad : the final equilibrium's torque, which continues the nominal past its end.
    sqp_iterations : QPs per step at most (1: the real-time iteration). The first is the Gauss-Newton RTI
        step; the others use the exact Hessian of the Lagrangian (the multipliers of the QP before), or
        Gauss-Newton where that window's QP would not be convex.
    terminal : the name of the terminal weight (``solver_MPC.TERMINALS``), for the records.
    solver, solver_options : the CasADi conic plugin of the QPs and its options.

    ``prep_time_s`` and ``feedback_time_s`` ``(steps,)`` time each step's phases (the SQP iterations after the
    first count as feedback: they need the measurement), ``iterations (steps,)`` counts its QPs; the counters
    ``steps_unconstrained``, ``steps_qp``, ``fallbacks`` and ``paths`` are those of ``solver_MPC.LTVMPC``,
    ``windows_converged`` counts the steps whose whole window iterate converged.
    """

    def __init__(self, model, x_nom, u_nom, Q, R, horizon, u_min, u_max, terminal_weights, gains, gain_end, u_pad,
                 sqp_iterations=SQP_ITERATIONS, terminal="cost-to-go", solver="daqp", solver_options=None):
        H = self.horizon = int(horizon)
        self.u_min, self.u_max, self.terminal = float(u_min), float(u_max), terminal
        self.sqp_iterations, self.solver_name = int(sqp_iterations), solver
        self.model, self.steps = model, len(u_nom)
        K = np.asarray(gains, dtype=float).reshape(-1, NX)
        K_ext = np.concatenate([K, np.broadcast_to(np.asarray(gain_end, dtype=float).reshape(NX), (H, NX))])
        self.x_ext, self.u_ext = extended_nominal(model, x_nom, u_nom, u_pad, H)
        self.refs = reference_rows(self.x_ext, self.u_ext, np.asarray(terminal_weights, dtype=float), K_ext, H)
        Q = np.asarray(Q, dtype=float)
        self.weights = np.concatenate([Q.ravel(), [float(R), self.u_min, self.u_max]])
        self._W_gn = np.tile(np.concatenate([Q.ravel(), np.zeros(NX), [float(R)]]), H)  # Gauss-Newton's Hessians
        self.nx, self.nz = NX * (H + 1), NX * (H + 1) + H
        self._sign = np.concatenate([np.ones(H), -np.ones(H)])
        self._build(solver, solver_options)
        self.reset()

    def _build(self, solver, solver_options):
        """The compiled kernels on their buffers (one loop), the batch kernels, the QP solver."""
        H = self.horizon
        fns = _compiled(self.model, H)
        self._prep, self._exact = Buffered(fns.prepare), Buffered(fns.prepare_exact)
        self._roll, self._lam = Buffered(fns.rollout), Buffered(fns.costates)
        for k in (self._prep, self._exact, self._lam):
            k.input("w")[:] = self.weights
        self._gn, self._ex = self._view(self._prep, self._W_gn), self._view(self._exact)
        self._z_in, self._ref_in = self._prep.input("Z"), self._prep.input("ref")
        self._ex_in = tuple(self._exact.input(k) for k in ("Z", "ref", "lam"))
        self._ex_huu = self._exact.output("huu")
        self._lam_in = tuple(self._lam.input(k) for k in ("lin", "W", "ref", "Zbar", "dZ"))
        self._lam_out = self._lam.output("lam")
        self._batch = [Sweep(kernels(self.model, H).prepare, constant=(1, 2), chunks=(c,)) for c in BATCH_CHUNKS]
        for sweep in self._batch:
            sweep.set_constant(2, self.weights)
        opts = dict(QP_OPTIONS[solver], error_on_fail=False)
        opts.update(QP_ACCURACY.get(solver, {}))
        opts.update(solver_options or {})
        self.solver = ca.conic("nmpc_qp", solver, {"h": ca.Sparsity.dense(H, H), "a": ca.Sparsity(0, H)}, opts)
        self._path = Buffered(qp_path_function(fns, self.solver, H))
        self._path.input("w")[:] = self.weights
        self._qpb = _QPBuffers(*(self._path.input(k) for k in ("lin", "W", "ref", "Zbar", "dU_free", "s", "dx0")),
                               *(self._path.output(k) for k in ("dX", "dU", "kkt")))
        self._dx1 = np.ones(NX + 1)
        self._dz = np.zeros(self.nz + H)

    @staticmethod
    def _view(kernel, W=None):
        """The ``_Prepared`` of a preparation kernel's output buffers (``W``: Gauss-Newton's, when it has none)."""
        out = kernel.output
        return _Prepared(out("Zbar"), out("M").reshape(-1, NX + 1), out("b"), out("e0"), out("lin"),
                         out("W") if W is None else W)

    def prepare_batch(self):
        """Build (compile, or load) the batch kernels now: before forking workers, so that they share them."""
        for sweep, length in zip(self._batch, BATCH_CHUNKS):
            sweep.prepare(length)
        return self

    def reset(self):
        """Zero the counters and forget the previous solutions (before a new closed loop)."""
        self.fallbacks = self.steps_unconstrained = self.steps_qp = self.windows_converged = 0
        self.paths = np.zeros(self.steps, dtype=int)
        self.prep_time_s, self.feedback_time_s = np.zeros(self.steps), np.zeros(self.steps)
        self.iterations = np.zeros(self.steps, dtype=int)
        self._next = None  # the step that continues the current loop(s)
        self._state = None  # a batch's (Zbar, dZ) after its last step (and its multipliers with SQP)
        self._lam_next = None  # one loop's multipliers for the next step (SQP)
        self._last = self._gn  # whose buffers hold one loop's last linearization point

    def keep(self, mask):
        """Keep only the loops ``mask`` of a batch (``loop.simulate`` drops the diverged ones)."""
        if self._state is not None:
            self._state = tuple(a[mask] for a in self._state)

    def reference(self, t):
        """The window problem of step ``t``: ``(x_ref (H+1, 4), u_ref (H,), P (4, 4))``."""
        H, nx, ref = self.horizon, self.nx, self.refs[t]
        return ref[:nx].reshape(H + 1, NX), ref[nx : nx + H], ref[nx + H : nx + H + NX * NX].reshape(NX, NX)

    def prepare_window(self, t, x_bar=None, u_bar=None, lam=None):
        """Prepare the window of step ``t`` at ``x_bar (H+1, 4)``, ``u_bar (H,)`` (default: the nominal's window),
        without the shift; with ``lam (H, 4)`` with the exact Hessian of the Lagrangian. For inspection and the
        tests: it uses the single-loop buffers, and the next call of the controller starts a new loop.
        Returns ``WindowQP``."""
        H, ref = self.horizon, self._cold_row(t)
        z = ref[: self.nz] if x_bar is None else np.concatenate([np.ravel(x_bar), u_bar])
        if lam is None:
            self._z_in[:], self._ref_in[:] = z, ref
            self._prep.evaluate()
            prep = self._gn
        else:
            self._exact.input("Z")[:], self._exact.input("ref")[:], self._exact.input("lam")[:] = z, ref, np.ravel(lam)
            self._exact.evaluate()
            prep = self._view(self._exact)
        self._window, self._next = (prep, ref), None
        lin = prep.lin.reshape(H, LIN)
        nx = self.nx
        return WindowQP(t, prep.zbar[:nx].reshape(H + 1, NX).copy(), prep.zbar[nx:].copy(),
                        lin[:, : NX * NX].reshape(H, NX, NX).copy(), lin[:, NX * NX : NX * NX + NX].copy(),
                        lin[:, NX * NX + NX :].copy(), prep.W.reshape(H, STAGE_HESSIAN).copy(),
                        ref[:nx].reshape(H + 1, NX).copy(), ref[nx : nx + H].copy(),
                        ref[nx + H : nx + H + NX * NX].reshape(NX, NX).copy())

    def solve_window(self, dx, shift=0.0):
        """The QP of the window prepared last for the measured error ``dx (4,)`` (relative to the nominal) and
        ``shift``: the fast path or the conic solver, as in a step. Returns ``WindowMove``."""
        prep, ref = self._window
        path, status = self._feedback_one(prep, np.asarray(dx, dtype=float), float(shift), ref)
        lam = self._lam
        lam.input("lin")[:], lam.input("W")[:], lam.input("ref")[:] = prep.lin, prep.W, ref
        lam.input("Zbar")[:], lam.input("dZ")[:] = prep.zbar, self._dz[: self.nz]
        lam.evaluate()
        H, nx = self.horizon, self.nx
        return WindowMove(self._dz[:nx].reshape(H + 1, NX).copy(), self._dz[nx : self.nz].copy(),
                          lam.output("lam").reshape(H, NX).copy(), path, status)

    def _cold_row(self, t):
        """The reference row of step ``t`` that linearizes at ``Z`` itself (a loop's first step)."""
        ref = self.refs[t].copy()
        ref[-1] = 0.0
        return ref

    def __call__(self, t, dx, shift=None):
        """The applied torque at step ``t`` for the (estimated) error ``dx`` (``(4,)`` or ``(n, 4)``) and
        the status (0: solved). ``shift`` is the input disturbance estimate: the model's torque is the
        commanded one plus ``shift``, and the bounds hold the commanded one. A call at a step that does not
        continue the previous call starts new loops from the nominal's window."""
        if np.ndim(dx) == 1:
            return self._one(t, dx, 0.0 if shift is None else float(shift))
        dx = np.asarray(dx, dtype=float)
        n = dx.shape[0]
        s = np.zeros(n) if shift is None else np.broadcast_to(np.asarray(shift, dtype=float), (n,))
        return self._many(t, dx, s)

    # ---- one loop ----------------------------------------------------------

    def _one(self, t, dx, s):
        if self.sqp_iterations > 1:
            return self._one_sqp(t, dx, s)
        clock = time.perf_counter
        c0 = clock()
        if self._next == t and self._state is None:  # continue: the previous solution, shifted in the kernel
            np.add(self._last.zbar, self._dz[: self.nz], out=self._z_in)
            self._ref_in[:] = self.refs[t]
        else:
            self._ref_in[:] = self._cold_row(t)
            self._z_in[:] = self._ref_in[: self.nz]
            self._state = None
        self._prep.evaluate()
        c1 = clock()
        path, status = self._feedback_one(self._gn, dx, s, self._ref_in)
        self._last = self._gn
        u = self._gn.zbar[self.nx] + self._dz[self.nx] - s
        self._count(t, path, 1, np.abs(self._dz[: self.nz]).max() <= SQP_TOL)
        self._next = t + 1
        self.feedback_time_s[t], self.prep_time_s[t] = clock() - c1, c1 - c0
        return min(max(u, self.u_min), self.u_max), status

    def _one_sqp(self, t, dx, s):
        """``_one`` with SQP iterations: ``_sqp_step`` from the previous solution and multipliers."""
        c0 = time.perf_counter()
        if self._next == t and self._state is None:
            Z, lam = self._last.zbar + self._dz[: self.nz], self._lam_next
        else:
            Z, lam, self._state = self.refs[t, : self.nz], None, None
        step = self._sqp_step(t, dx, s, Z, lam)
        self._last, self._lam_next = step.prep, step.lam_next
        u = self._last.zbar[self.nx] + self._dz[self.nx] - s
        self._count(t, step.path, step.iterations, np.abs(self._dz[: self.nz]).max() <= SQP_TOL)
        self._next = t + 1
        self.feedback_time_s[t], self.prep_time_s[t] = time.perf_counter() - c0 - step.prep_s, step.prep_s
        return min(max(u, self.u_min), self.u_max), step.status

    def _sqp_step(self, t, dx, s, Z, lam):
        """One SQP step of one loop on the single-loop buffers, from its previous solution ``Z`` (to be shifted)
        and the multipliers ``lam (H, 4)`` of its last QP, shifted; ``lam = None`` starts a loop at ``Z``, the
        nominal's window. The first QP uses the exact Hessian too (Gauss-Newton at a start, or where it would
        not be convex); the iterations follow (``_iterate``). Returns ``_Solved`` with the multipliers for
        the next step and the preparation's time."""
        c0 = time.perf_counter()
        ref = self.refs[t] if lam is not None else self._cold_row(t)
        prep = self._gn
        if lam is not None:
            (ex_Z, ex_ref, ex_lam) = self._ex_in
            ex_Z[:], ex_ref[:], ex_lam[:] = Z, ref, lam
            self._exact.evaluate()
            prep = self._ex if self._ex_huu[0] > HUU_FLOOR else self._gn
        if prep is self._gn:
            self._z_in[:], self._ref_in[:] = Z, ref
            self._prep.evaluate()
        prep_s = time.perf_counter() - c0
        path, status = self._feedback_one(prep, dx, s, ref)
        done = self._iterate(dx, s, self.refs[t], prep, path, status)
        lin, W, lam_ref, zbar, dZ = self._lam_in
        lin[:], W[:], lam_ref[:], zbar[:], dZ[:] = done.prep.lin, done.prep.W, ref, done.prep.zbar, self._dz[: self.nz]
        self._lam.evaluate()
        lam = self._lam_out.reshape(self.horizon, NX)
        return done._replace(lam_next=np.concatenate([lam[1:], lam[-1:]]).ravel(), prep_s=prep_s)

    def _count(self, t, path, iterations, converged):
        self.iterations[t] = iterations
        self.windows_converged += int(converged)
        if path == PATH_QP:
            self.steps_qp += 1
            self.paths[t] = PATH_QP
        else:
            self.steps_unconstrained += 1

    def _feedback_one(self, prep, dx, s, ref):
        """Embed the measured state and solve the window's QP prepared in ``prep`` (with the reference row
        ``ref``) into ``self._dz``; returns ``(path, status)``."""
        dx1, dz = self._dx1, self._dz
        np.subtract(dx, prep.e0, out=dx1[:NX])
        np.matmul(prep.M, dx1, out=dz)
        v = dz[self.nx :]
        if (v <= prep.b).all() if s == 0.0 else (v - s * self._sign <= prep.b).all():
            return PATH_UNCONSTRAINED, STATUS_OK
        return PATH_QP, self._solve_qp(prep, ref, dz, dx1[:NX], s)

    def _iterate(self, dx, s, ref, prep, path, status):
        """The SQP iterations after the first at one step, on the single-loop buffers: ``prep`` holds the last
        linearization point, ``self._dz`` its QP's solution. Each iteration prepares the window at the new
        iterate with the exact Hessian and the last QP's multipliers (Gauss-Newton where that QP would not be
        convex), and solves its QP, until the applied torque moves by at most ``SQP_TOL``. Returns ``_Solved``."""
        ref = ref.copy()
        ref[-1] = 0.0  # linearize at the iterate itself
        (lin, W, lam_ref, zbar, dZ), (Z, ex_ref, lam), iterations = self._lam_in, self._ex_in, 1
        lam_ref[:], ex_ref[:] = ref, ref
        while iterations < self.sqp_iterations and abs(self._dz[self.nx]) > SQP_TOL:
            lin[:], W[:], zbar[:], dZ[:] = prep.lin, prep.W, prep.zbar, self._dz[: self.nz]
            self._lam.evaluate()
            np.add(prep.zbar, self._dz[: self.nz], out=Z)
            lam[:] = self._lam_out
            self._exact.evaluate()
            if self._ex_huu[0] > HUU_FLOOR:
                prep = self._ex
            else:  # not convex there: a Gauss-Newton iteration
                self._z_in[:] = Z
                self._ref_in[:] = ref
                self._prep.evaluate()
                prep = self._gn
            again, st = self._feedback_one(prep, dx, s, ref)
            path, status, iterations = max(path, again), max(status, st), iterations + 1
        return _Solved(prep, path, status, iterations)

    def _solve_qp(self, prep, ref, dz, dx0, s):
        """The condensed QP of one loop's window (``prep``) by the conic solver, checked by its optimality
        residual; writes its solution into ``dz[:nz]`` (the states by the linearized dynamics) and returns the
        status. On a failure ``dz`` holds the unconstrained move clipped to the bounds, and a fallback is
        counted."""
        H, nx, q = self.horizon, self.nx, self._qpb
        q.lin[:], q.W[:], q.ref[:], q.zbar[:] = prep.lin, prep.W, ref, prep.zbar
        q.du[:], q.s[0], q.dx0[:] = dz[nx : nx + H], s, dx0
        self._path.evaluate()
        if q.kkt[0] <= KKT_TOL:
            dz[:nx], dz[nx : nx + H] = q.dX, q.dU
            return STATUS_OK
        self.fallbacks += 1
        ubar = prep.zbar[nx:]
        roll = self._roll
        roll.input("lin")[:], roll.input("dx0")[:] = prep.lin, dx0
        np.clip(q.du, self.u_min + s - ubar, self.u_max + s - ubar, out=roll.input("dU"))
        roll.evaluate()
        dz[:nx], dz[nx : nx + H] = roll.output("dX"), roll.input("dU")
        return STATUS_INVALID if np.isfinite(q.kkt[0]) else STATUS_SOLVER

    # ---- a batch of loops ---------------------------------------------------

    def _prepare_batch(self, Z, ref):
        """The preparation kernel on every row of ``Z (n, nz)`` with the reference row ``ref``: the arrays
        ``(Zbar, M, b, e0, lin)``, one row per loop. The compiled kernels have fixed lengths
        (``BATCH_CHUNKS``): whole blocks of 64 loops, then the rest by 8, or by one more block of 64 when
        that pads at most ``BATCH_PAD`` loops."""
        n, big = Z.shape[0], BATCH_CHUNKS[0]
        split = n - n % big if n % big <= big - BATCH_PAD else n
        parts = []
        for sweep, rows in zip(self._batch, (slice(0, split), slice(split, n))):
            if rows.stop > rows.start:
                sweep.set_constant(1, ref)
                parts.append(sweep(Z[rows]))
        if len(parts) == 1:
            return parts[0]
        return [np.concatenate([p[k] for p in parts]) for k in range(len(parts[0]))]

    def _rows(self, prepared, i):
        """Loop ``i``'s ``_Prepared`` in a batch's arrays."""
        zbar, M, b, e0, lin = (a[i] for a in prepared)
        return _Prepared(zbar, M.reshape(-1, NX + 1), b, e0, lin, self._W_gn)

    def _feedback_many(self, dx, s, prepared, ref):
        """``_feedback_one`` for a batch: ``(dZ (n, nz + H), qp (n,) bool, status (n,))``."""
        zbar, M, b, e0, lin = prepared
        n = dx.shape[0]
        dx1 = np.ones((n, NX + 1))
        np.subtract(dx, e0, out=dx1[:, :NX])
        dZ = np.matmul(M.reshape(n, -1, NX + 1), dx1[:, :, None])[:, :, 0]
        inside = np.all(dZ[:, self.nx :] - s[:, None] * self._sign <= b, axis=1)
        status = np.zeros(n, dtype=int)
        for i in np.flatnonzero(~inside):
            status[i] = self._solve_qp(self._rows(prepared, i), ref, dZ[i], dx1[i, :NX], s[i])
        return dZ, ~inside, status

    def _many_sqp(self, t, dx, s):
        """``_many`` with SQP iterations: each loop's ``_sqp_step`` in turn, its state kept in the batch's
        arrays (``(Zbar, dZ, lam)``)."""
        n, nz = dx.shape[0], self.nz
        if self._next == t and self._state is not None and len(self._state[0]) == n:
            zbar, dZ, lam = self._state
            Z = zbar + dZ
        else:
            Z, lam = np.broadcast_to(self.refs[t, :nz], (n, nz)), [None] * n
        zbar, dZ, lam_next = np.empty((n, nz)), np.empty((n, nz)), np.empty((n, NX * self.horizon))
        u, status, prep_s, iterations, c0 = np.empty(n), np.zeros(n, dtype=int), 0.0, 1, time.perf_counter()
        for i in range(n):
            step = self._sqp_step(t, dx[i], s[i], Z[i], lam[i])
            zbar[i], dZ[i], lam_next[i], status[i] = step.prep.zbar, self._dz[:nz], step.lam_next, step.status
            u[i], prep_s = zbar[i, self.nx] + dZ[i, self.nx] - s[i], prep_s + step.prep_s
            iterations = max(iterations, step.iterations)
            self._count(t, step.path, step.iterations, np.abs(dZ[i]).max() <= SQP_TOL)
        self.iterations[t] = iterations
        self._state, self._next = (zbar, dZ, lam_next), t + 1
        self.feedback_time_s[t], self.prep_time_s[t] = time.perf_counter() - c0 - prep_s, prep_s
        return np.clip(u, self.u_min, self.u_max), status

    def _many(self, t, dx, s):
        if self.sqp_iterations > 1:
            return self._many_sqp(t, dx, s)
        clock = time.perf_counter
        c0 = clock()
        n, nz = dx.shape[0], self.nz
        if self._next == t and self._state is not None and len(self._state[0]) == n:
            zbar, dZ = self._state
            ref, Z = self.refs[t], zbar + dZ
        else:
            ref = self._cold_row(t)
            Z = np.broadcast_to(ref[:nz], (n, nz))
        prepared = self._prepare_batch(Z, ref)
        c1 = clock()
        dZ, qp, status = self._feedback_many(dx, s, prepared, ref)
        zbar = prepared[0]
        self._state, self._next = (zbar, dZ[:, :nz]), t + 1
        self.iterations[t] = 1
        self.windows_converged += int(np.count_nonzero(np.abs(dZ[:, :nz]).max(axis=1) <= SQP_TOL))
        n_qp = int(np.count_nonzero(qp))
        self.steps_qp += n_qp
        self.steps_unconstrained += n - n_qp
        u = np.clip(zbar[:, self.nx] + dZ[:, self.nx] - s, self.u_min, self.u_max)
        self.feedback_time_s[t], self.prep_time_s[t] = clock() - c1, c1 - c0
        return u, status
