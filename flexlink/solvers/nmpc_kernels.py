"""The non-linear MPC's window kernels (``nmpc``): CasADi functions of one window, built from one stage
function each that CasADi loops over (``mapaccum``), so that their code, and the time to compile it, does
not grow with the horizon.

Notation (``nmpc``'s docstring): a window of ``H`` stages, ``Z = [X (H+1, 4), U (H,)]`` its trajectory
(``window_layout``, ``nz = 4 (H+1) + H`` numbers), its reference row ``[Xr (H+1, 4), Ur (H,), P (4, 4), K (4,),
flag]`` (``ref_layout``), the weights ``[Q (4, 4), R, u_min, u_max]`` (``WEIGHTS``). Per stage the kernels
exchange the flat vectors of ``ltv_solver_LQR.box_layouts``: ``lin = [A, B, c]`` (24), ``W = [Q_i, S_i, R_i]``
(21), ``g = [q_i, r_i]`` (5), and the value ``[P, p]`` (20). Every input and output has a name; an array
with one row per stage (numpy, C order) is the buffer of a CasADi ``(k, H)`` input.

- ``prepare`` (``exact``: with the Lagrangian's Hessian): the shift, the linearization, the affine LQR of
  the deviations backward (``ltv_solver_LQR.riccati_stage``) and its closed loop forward as the affine map
  ``dZ = M [dx0; 1]``, and the QP's data for the structured and the condensed solvers.
- ``condense_function``: the condensed Hessian of the window's QP in ``dU`` (``O(H^2)``), for the conic
  plugins only (its code holds an ``H x H`` identity).
- ``rollout``: the states of the linearized dynamics for given inputs.
- ``costates``: the QP's multipliers of the dynamics, for the next SQP iteration's Hessian.

And their inputs: the reference rows of every window (``extended_nominal``, ``reference_rows``) and a ``Feed``
of a preparation's outputs into the next kernel's inputs.
"""

import functools
from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import NX
from flexlink.base.fastcall import Buffered, compiled, mat
from flexlink.base.layout import Layout
from flexlink.base.scan import reversed_columns
from ltv_solver_LQR import box_layouts, riccati_stage
from solver_MPC import BOUND_TOL

STAGE = box_layouts(NX)  # per stage: lin (A, B, c), weights (Q, S, R), grad (q, r), value (P, p)
WEIGHTS = Layout(Q=(NX, NX), R=(), u_min=(), u_max=())
POLICY = Layout(K=(NX,), sigma=())


def window_layout(H):
    """A window's trajectory ``Z``: ``X (H+1, 4)`` then ``U (H,)``."""
    return Layout(X=(H + 1, NX), U=(H,))


def ref_layout(H):
    """A window's reference row: ``Xr (H+1, 4)``, ``Ur (H,)``, the terminal weight ``P``, the tail gain ``K``
    (the move appended when the window shifts) and ``flag`` (1: shift ``Z`` first; 0: linearize at ``Z``)."""
    return Layout(Xr=(H + 1, NX), Ur=(H,), P=(NX, NX), K=(NX,), flag=())


def _backward_stage(model, exact=False):
    """One stage of the window's backward sweep: the linearization and the affine LQR's Riccati step.

    ``(V_next, x, u, x_next, xr, ur, w[, lam]) -> (V, lin, g, policy[, W, huu])``: ``A, B`` the step's
    Jacobians at ``(x, u)``, ``c`` its defect, ``q = Q (x - xr)``, ``r = R (u - ur)``, the Gauss-Newton stage
    Hessian ``blkdiag(Q, R)``, or with ``exact`` that of the Lagrangian, ``blkdiag(Q, R) + hess(lam' f)``
    (``lam = lam_{i+1}``), returned as ``W`` with the stage's ``Huu``.
    """
    V = ca.SX.sym("V_next", STAGE.value.size)
    x, u, x_next, xr, ur = (ca.SX.sym(k, n) for k, n in (("x", NX), ("u", 1), ("x_next", NX), ("xr", NX), ("ur", 1)))
    w = ca.SX.sym("w", WEIGHTS.size)
    weights, value = WEIGHTS.split(w), STAGE.value.split(V)
    Q, R = weights["Q"], weights["R"]
    A_flat, B = model.jac(x, u)
    A = mat(A_flat, NX, NX)
    c = model.step(x, u) - x_next
    q, r = Q @ (x - xr), R * (u - ur)
    inputs, names, Qi, Si, Ri = [V, x, u, x_next, xr, ur, w], ["V_next", "x", "u", "x_next", "xr", "ur", "w"], Q, \
        ca.SX.zeros(1, NX), R
    if exact:
        lam = ca.SX.sym("lam", NX)
        inputs, names = inputs + [lam], names + ["lam"]
        Hm = mat(model.hess(x, u, lam), NX + 1, NX + 1)
        Qi, Si, Ri = Q + Hm[:NX, :NX], Hm[NX, :NX], R + Hm[NX, NX]
    K, sigma, Huu, P, p = riccati_stage(value["P"], value["p"], A, B, Qi, Ri, Si, q, r, c)
    outputs = [STAGE.value.join(P=(P + P.T) / 2, p=p), STAGE.lin.join(A=A, B=B, c=c), STAGE.grad.join(q=q, r=r),
               POLICY.join(K=K.T, sigma=sigma)]
    out_names = ["V", "lin", "g", "policy"]
    if exact:
        outputs, out_names = outputs + [STAGE.weights.join(Q=Qi, S=Si.T, R=Ri), Huu], out_names + ["W", "huu"]
    # the step, its Jacobians and its Hessian share most of their terms: each is computed once
    return ca.Function("nmpc_backward_exact" if exact else "nmpc_backward", inputs, ca.cse(outputs), names,
                       out_names)


def _policy_stage():
    """The closed loop of the window's LQR policy as an affine map of ``[dx0; 1]``.

    ``(T (4 x 5) row-major, lin, policy) -> (T_next, urow (5))`` with ``dx_i = T_i [dx0; 1]``,
    ``du_i = K T_i [dx0; 1] + sigma``, ``dx_{i+1} = A dx_i + B du_i + c``.
    """
    T, lin, pol = ca.SX.sym("T", NX * (NX + 1)), ca.SX.sym("lin", STAGE.lin.size), ca.SX.sym("policy", POLICY.size)
    d, k = STAGE.lin.split(lin), POLICY.split(pol)
    Tm = mat(T, NX, NX + 1)
    unit = ca.DM.zeros(1, NX + 1)
    unit[NX] = 1
    urow = k["K"].T @ Tm + k["sigma"] * unit
    T_next = d["A"] @ Tm + d["B"] @ urow + d["c"] @ unit
    return ca.Function("nmpc_policy", [T, lin, pol], [ca.vec(T_next.T), urow.T], ["T", "lin", "policy"],
                       ["T_next", "urow"])


class _Window(NamedTuple):
    """A window kernel's trajectory and reference as CasADi matrices (columns are stages)."""

    X: ca.MX  # (4, H+1)
    U: ca.MX  # (1, H)
    Xr: ca.MX  # (4, H+1)
    Ur: ca.MX  # (1, H)
    P: ca.MX  # (4, 4) terminal weight
    K: ca.MX  # (1, 4) the tail's gain
    flag: ca.MX  # 1: shift Z first; 0: linearize at Z itself


def _window(H, Z, ref):
    z, r = window_layout(H).split(Z), ref_layout(H).split(ref)
    return _Window(z["X"].T, z["U"].T, r["Xr"].T, r["Ur"].T, r["P"], r["K"].T, r["flag"])


def _shifted(win, step):
    """The linearization point: ``Z`` shifted by one step (``flag = 1``), its tail the tail gain's move
    from the last state, or ``Z`` itself (``flag = 0``)."""
    H = win.U.shape[1]
    x_last = win.X[:, H]
    u_tail = win.Ur[H - 1] + win.K @ (x_last - win.Xr[:, H - 1])
    Xs = ca.horzcat(win.X[:, 1:], step(x_last, u_tail))
    Us = ca.horzcat(win.U[:, 1:], u_tail)
    return win.flag * Xs + (1 - win.flag) * win.X, win.flag * Us + (1 - win.flag) * win.U


def _affine_map(H, stages, policy):
    """``M (4 (H+1) + 2H, 5)`` row-major: the states' rows ``T_0 .. T_H`` of ``dZ = M [dx0; 1]``, then the
    inputs' rows and their negatives (for the test of the bounds ``[dU; -dU] <= b``)."""
    T0 = ca.densify(ca.horzcat(ca.DM.eye(NX), ca.DM.zeros(NX, 1)))  # dense: M needs no pattern of its zeros
    Ts, urows = _policy_stage().mapaccum(H)(ca.vec(T0.T), stages, policy)
    rows = ca.horzcat(T0.T, ca.reshape(Ts, NX + 1, NX * H))  # T_i' side by side: the rows, as columns
    return ca.vec(ca.horzcat(rows, urows, -urows))


def _prepare_function(model, H, exact=False):
    """The preparation of one window as one CasADi function (see the module docstring).

    Inputs ``Z (nz)``, ``ref``, ``w (19)`` (with ``exact`` also ``lam (4, H)``, the multipliers of the dynamics
    ``lam_1 .. lam_H``: ``lam_{i+1}`` for stage ``i``). Outputs ``Zbar (nz)`` the linearization point, ``M`` the
    affine map (``_affine_map``), ``b (2H)`` the bounds of ``[dU; -dU]`` (with ``BOUND_TOL``), ``e0 (4)``
    ``xbar_0 - xr_0``, the QP's stages ``lin (24, H)``, ``g (5, H)``, its terminal value ``V_end (20)`` and the
    bounds of ``dU`` before the shift ``lo = u_min - Ubar``, ``hi = u_max - Ubar`` ``(1, H)``; with ``exact``
    also ``W (21, H)`` the stages' Hessians and ``huu`` the smallest ``Huu`` of the window (positive: the
    window's QP is convex).
    """
    Z, ref, w = ca.MX.sym("Z", window_layout(H).size), ca.MX.sym("ref", ref_layout(H).size), ca.MX.sym(
        "w", WEIGHTS.size)
    lam = ca.MX.sym("lam", NX, H)
    win, weights = _window(H, Z, ref), WEIGHTS.split(w)
    X, U = _shifted(win, model.step)
    V_end = STAGE.value.join(P=win.P, p=win.P @ (X[:, H] - win.Xr[:, H]))
    stages = [reversed_columns(a) for a in (X[:, :H], U, X[:, 1:], win.Xr[:, :H], win.Ur)] + [w @ ca.DM.ones(1, H)]
    if exact:
        stages.append(reversed_columns(lam))
    _, lin, g, policy, *extra = (reversed_columns(a) for a in _backward_stage(model, exact).mapaccum(H)(V_end, *stages))
    lo, hi = weights["u_min"] - U, weights["u_max"] - U
    outputs = {"Zbar": ca.vertcat(ca.vec(X), U.T), "M": _affine_map(H, lin, policy),
               "b": ca.vertcat(hi.T, -lo.T) + BOUND_TOL, "e0": X[:, 0] - win.Xr[:, 0], "lin": lin, "g": g,
               "V_end": V_end, "lo": lo, "hi": hi}
    inputs = {"Z": Z, "ref": ref, "w": w}
    if exact:
        inputs["lam"] = lam
        outputs.update(W=extra[0], huu=ca.mmin(extra[1]))
    return ca.Function(f"nmpc_prepare_exact_{H}" if exact else f"nmpc_prepare_{H}", list(inputs.values()),
                       [ca.densify(o) for o in outputs.values()], list(inputs), list(outputs))


def _lyapunov_stage():
    """``(V_{j+1} (16), lin_j, W_j) -> (V_j = Q_j + A' V_{j+1} A, [a_j = A' V_{j+1} B + S_j', d_j = R_j +
    B' V_{j+1} B])`` (backward)."""
    V, lin, W = ca.SX.sym("V", NX * NX), ca.SX.sym("lin", STAGE.lin.size), ca.SX.sym("W", STAGE.weights.size)
    d, w = STAGE.lin.split(lin), STAGE.weights.split(W)
    Vm, A, B = mat(V, NX, NX), d["A"], d["B"]
    VB = Vm @ B
    return ca.Function("nmpc_lyapunov", [V, lin, W], [ca.vec((w["Q"] + A.T @ Vm @ A).T),
                                                      ca.vertcat(A.T @ VB + w["S"], w["R"] + B.T @ VB)],
                       ["V_next", "lin", "W"], ["V", "ad"])


def _condense_stage(H):
    """``(S_j (4 x H), lin_j, [a_j, d_j], e_j) -> (S_{j+1} = A S_j + B e_j', row_j = a_j' S_j + d_j e_j')``:
    ``S_j`` is the response of ``dx_j`` to ``dU`` (zero in the columns ``k >= j``), ``row_j`` row ``j`` of the
    condensed Hessian up to its diagonal."""
    S, lin, ad, e = ca.SX.sym("S", NX * H), ca.SX.sym("lin", STAGE.lin.size), ca.SX.sym("ad", NX + 1), ca.SX.sym(
        "e", H)
    d = STAGE.lin.split(lin)
    Sm = ca.reshape(S, NX, H)
    return ca.Function("nmpc_condense", [S, lin, ad, e], [ca.vec(d["A"] @ Sm + d["B"] @ e.T),
                                                         (ad[:NX].T @ Sm).T + ad[NX] * e],
                       ["S", "lin", "ad", "e"], ["S_next", "row"])


def _condense_function(H):
    """The condensed Hessian of a window's QP ``min 1/2 dU' Hc dU + g' dU``: inputs ``lin (24, H)``, ``W (21,
    H)`` the stages' Hessians, ``V_end`` (its ``P``), ``dU_free`` (the unconstrained minimizer, from the affine
    map); outputs ``Hc (H, H)``: ``Hc_jj = R_j + B_j' V_{j+1} B_j`` and ``Hc_jk = (B_j' V_{j+1} A_j + S_j)
    A_{j-1} ... A_{k+1} B_k`` (``j > k``), with ``V_H = P``, ``V_j = Q_j + A_j' V_{j+1} A_j`` (O(H^2) numbers,
    never the states' sensitivities of every stage), and ``g = -Hc dU_free``.
    """
    lin, W = ca.MX.sym("lin", STAGE.lin.size, H), ca.MX.sym("W", STAGE.weights.size, H)
    V_end, dU = ca.MX.sym("V_end", STAGE.value.size), ca.MX.sym("dU_free", H)
    P = STAGE.value.split(V_end)["P"]
    _, ad = _lyapunov_stage().mapaccum(H)(ca.vec(P.T), reversed_columns(lin), reversed_columns(W))
    _, rows = _condense_stage(H).mapaccum(H)(ca.DM.zeros(NX * H), lin, reversed_columns(ad), ca.DM.eye(H))
    L = rows.T  # lower triangle with the diagonal, row j = stage j
    Hc = L + L.T - ca.diag(ca.diag(L))
    return ca.Function(f"nmpc_condense_{H}", [lin, W, V_end, dU], [ca.densify(ca.vec(Hc)), ca.densify(-Hc @ dU)],
                       ["lin", "W", "V_end", "dU_free"], ["Hc", "g"])


def _costate_stage():
    """``(lam_{i+1}, lin_i, W_i, g_i, dx_i, du_i) -> lam_i = q_i + Q_i dx_i + S_i' du_i + A_i' lam_{i+1}`` (the
    QP's stationarity in ``dx_i``)."""
    lam, lin, W, g = (ca.SX.sym(k, n) for k, n in (("lam_next", NX), ("lin", STAGE.lin.size),
                                                  ("W", STAGE.weights.size), ("g", STAGE.grad.size)))
    dx, du = ca.SX.sym("dx", NX), ca.SX.sym("du")
    d, w, gr = STAGE.lin.split(lin), STAGE.weights.split(W), STAGE.grad.split(g)
    return ca.Function("nmpc_costate", [lam, lin, W, g, dx, du],
                       [gr["q"] + w["Q"] @ dx + w["S"] * du + d["A"].T @ lam],
                       ["lam_next", "lin", "W", "g", "dx", "du"], ["lam"])


def _costate_function(H):
    """The QP's multipliers of the dynamics at its solution ``dX (4, H+1)``, ``dU (1, H)``: ``lam (4, H) = lam_1
    .. lam_H``, ``lam_H = P dx_H + p_H`` (``V_end``), then ``_costate_stage`` backward; inputs ``lin``, ``W``,
    ``g``, ``V_end``, ``dX``, ``dU``."""
    lin, W, g = ca.MX.sym("lin", STAGE.lin.size, H), ca.MX.sym("W", STAGE.weights.size, H), ca.MX.sym(
        "g", STAGE.grad.size, H)
    V_end, dX, dU = ca.MX.sym("V_end", STAGE.value.size), ca.MX.sym("dX", NX, H + 1), ca.MX.sym("dU", 1, H)
    value = STAGE.value.split(V_end)
    lam_H = value["P"] @ dX[:, H] + value["p"]
    # every stage backward (lam_0 too, unused), so that one exchange matrix reverses them all
    back = _costate_stage().mapaccum(H)(lam_H, *(reversed_columns(a) for a in (lin, W, g, dX[:, :H], dU)))
    lam = ca.horzcat(reversed_columns(back)[:, 1:], lam_H)
    return ca.Function(f"nmpc_costates_{H}", [lin, W, g, V_end, dX, dU], [ca.densify(lam)],
                       ["lin", "W", "g", "V_end", "dX", "dU"], ["lam"])


def _rollout_function(H):
    """``(lin, dx0 (4), dU (1, H)) -> dX (4, H+1)``: the linearized dynamics ``dx_{i+1} = A dx_i + B du_i + c``."""
    x, lin, u = ca.SX.sym("x", NX), ca.SX.sym("lin", STAGE.lin.size), ca.SX.sym("u")
    d = STAGE.lin.split(lin)
    step = ca.Function("nmpc_linear_step", [x, lin, u], [d["A"] @ x + d["B"] * u + d["c"]])
    lin_in, dx0, dU = ca.MX.sym("lin", STAGE.lin.size, H), ca.MX.sym("dx0", NX), ca.MX.sym("dU", 1, H)
    xs = step.mapaccum(H)(dx0, lin_in, dU)
    return ca.Function(f"nmpc_rollout_{H}", [lin_in, dx0, dU], [ca.densify(ca.horzcat(dx0, xs))],
                       ["lin", "dx0", "dU"], ["dX"])


def qp_path_function(cond, roll, qp, H):
    """The condensed QP's path as one function: the condensed Hessian (``cond``, ``condense_function``), the
    solution by the conic solver ``qp`` within ``lo <= dU <= hi``, the states by the linearized dynamics (``roll``,
    the rollout kernel), and
    its optimality certificate. Inputs those of the condensing kernel, ``lo``, ``hi`` and ``dx0``; outputs ``dX
    (4, H+1)``, ``dU (H)`` and ``kkt``, the largest of the bounds' violation and the box QP's natural residual
    ``|dU - clip(dU - (Hc dU + g) / diag(Hc), lo, hi)|`` [N m], which is 0 exactly at the QP's solution (a
    check of the solution that does not rely on the solver's own report)."""
    args = [ca.MX.sym(cond.name_in(i), cond.sparsity_in(i)) for i in range(cond.n_in())]
    lo, hi, dx0 = ca.MX.sym("lo", H), ca.MX.sym("hi", H), ca.MX.sym("dx0", NX)
    Hc, g = cond(*args)
    Hm = ca.reshape(Hc, H, H)
    dU = qp(h=Hm, g=g, lbx=lo, ubx=hi, x0=ca.DM.zeros(H))["x"]
    step = dU - ca.fmin(ca.fmax(dU - (Hm @ dU + g) / ca.diag(Hm), lo), hi)
    kkt = ca.fmax(ca.mmax(ca.fabs(step)), ca.mmax(ca.fmax(lo - dU, dU - hi)))
    names = [cond.name_in(i) for i in range(cond.n_in())]
    return ca.Function(f"nmpc_qp_path_{H}", args + [lo, hi, dx0], [roll(args[0], dx0, dU.T), dU, kkt],
                       names + ["lo", "hi", "dx0"], ["dX", "dU", "kkt"])


class Kernels(NamedTuple):
    """The window functions of one model and horizon (CasADi, not yet compiled)."""

    prepare: ca.Function  # Gauss-Newton: the real-time iteration's preparation
    prepare_exact: ca.Function  # the exact Hessian of the Lagrangian: SQP iterations after the first
    rollout: ca.Function
    costates: ca.Function


@functools.lru_cache(maxsize=16)
def kernels(model, horizon):
    """The ``Kernels`` of ``model`` (a ``dynamics.Model``) for windows of ``horizon`` steps, built once."""
    H = horizon
    return Kernels(_prepare_function(model, H), _prepare_function(model, H, exact=True), _rollout_function(H),
                   _costate_function(H))


@functools.lru_cache(maxsize=16)
def condense_function(horizon):
    """The condensing kernel (``_condense_function``), built once per horizon and only for a conic plugin: its
    size grows as ``H^2``."""
    return _condense_function(horizon)


@functools.lru_cache(maxsize=16)
def compiled_kernels(model, horizon):
    """``kernels`` compiled to C (each once per machine: the compile cache)."""
    return Kernels(*(compiled(f) for f in kernels(model, horizon)))


@functools.lru_cache(maxsize=16)
def compiled_condense(horizon):
    """``condense_function`` compiled to C, loaded once a process (its C code grows as ``H^2``)."""
    return compiled(condense_function(horizon))


# --------------------------------------------------------------------------
# The kernels' inputs: the windows' reference rows, and a feed of their data.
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
    """One reference row per window ``t`` (``nmpc_kernels.ref_layout``): ``x_ext[t:t+H+1]``, ``u_ext[t:t+H]``,
    ``P_t``, the tail gain of step ``t+H-1`` and the shift flag 1."""
    H, steps = horizon, terminal_weights.shape[0]
    win_x = np.lib.stride_tricks.sliding_window_view(x_ext[: steps + H], H + 1, axis=0)[:steps]  # (steps, 4, H+1)
    win_u = np.lib.stride_tricks.sliding_window_view(u_ext[: steps + H - 1], H)[:steps]
    return ref_layout(H).pack((steps,), Xr=win_x.transpose(0, 2, 1), Ur=win_u, P=terminal_weights,
                              K=tail_gains[H - 1 : H - 1 + steps], flag=1.0)


class Feed:
    """Feeds a kernel's data inputs ``names`` from a preparation's rows: bound in place to the buffers of the
    single-loop preparations ``in_place`` (no copy; rebound when the rows come from the other), copied into its
    own ``buffers`` for a batch's rows. ``bind(name, array)`` rebinds one input."""

    def __init__(self, bind, buffers, names, in_place):
        self.bind, self.buffers, self.names, self.in_place, self.bound = bind, buffers, names, in_place, None

    def __call__(self, rows):
        if any(rows is r for r in self.in_place):
            if self.bound is not rows:
                for name in self.names:
                    self.bind(name, rows[name])
                self.bound = rows
            return
        if self.bound is not None:
            for name in self.names:
                self.bind(name, self.buffers[name])
            self.bound = None
        for name in self.names:
            self.buffers[name][:] = rows[name]
