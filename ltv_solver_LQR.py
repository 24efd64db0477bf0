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
from flexlink.base.fastcall import Sweep
from flexlink.base.layout import Layout
from flexlink.base.scan import LENGTHS, Scan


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


def riccati_stage(P, p, A, B, Q, R, S, q, r, c, fixed=None, value=None):
    """One backward step of the affine LQR, ``(P, p)_{t+1} -> (P, p)_t``, on CasADi matrices.

    The formulas of the module docstring: ``P (n, n)``, ``p (n, 1)``, ``A (n, n)``, ``B (n, m)``,
    ``Q (n, n)``, ``R (m, m)``, ``S (m, n)``, ``q (n, 1)``, ``r (m, 1)``, ``c (n, 1)``. Returns
    ``(K (m, n), sigma (m, 1), Huu (m, m), P_t, p_t)``; ``P_t`` is symmetric up to rounding, and the
    caller chooses how to carry it. The one definition of the step: the TV-LQR sweep below, Newton's
    backward kernel, the MPC's window gains and the box-constrained passes all build on it.

    With ``fixed`` (a scalar, 0 or 1; one input): where it is 1 the input is not a decision but fixed at
    ``value`` (a bound active), so ``K = 0``, ``sigma = value`` and ``(P, p)_t`` is the cost-to-go of that
    input (the same formulas with that policy); where it is 0 the step is the free one, bit for bit.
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
    if fixed is not None:  # exact: x * 1 = x and x * 0 + 0 = 0 for finite x
        K, sigma = (1 - fixed) * K, (1 - fixed) * sigma + fixed * value
    P_new = Q + A.T @ P @ A + Hux.T @ K
    p_new = q + A.T @ Pc_p + Hux.T @ sigma
    return K, sigma, Huu, P_new, p_new


class StageLayouts(NamedTuple):
    """The flat vectors of the sweeps (``Layout``, matrices row-major) for ``n`` states and ``m`` inputs."""

    stage: Layout  # a stage's data: A (n, n), B (n, m), Q (n, n), R (m, m), S (m, n), q (n,), r (m,), c (n,)
    value: Layout  # a value function: P (n, n), p (n,)
    policy: Layout  # K (m, n), sigma (m,), Huu (m, m)


@functools.lru_cache(maxsize=16)
def stage_layouts(n, m):
    return StageLayouts(Layout(A=(n, n), B=(n, m), Q=(n, n), R=(m, m), S=(m, n), q=(n,), r=(m,), c=(n,)),
                        Layout(P=(n, n), p=(n,)), Layout(K=(m, n), sigma=(m,), Huu=(m, m)))


@functools.lru_cache(maxsize=16)
def riccati_step(n, m):
    """``riccati_stage`` as a CasADi function ``(Pp, data) -> (Pp_t, policy)`` on flat vectors
    (``stage_layouts``): ``Pp = [P, p]`` and ``Pp_t`` (``P_t`` symmetrized) the values, ``data`` the stage,
    ``policy = [K, sigma, Huu]``."""
    L = stage_layouts(n, m)
    Pp, data = ca.SX.sym("Pp", L.value.size), ca.SX.sym("data", L.stage.size)
    v = L.value.split(Pp)
    K, sigma, Huu, P_new, p_new = riccati_stage(v["P"], v["p"], **L.stage.split(data))
    return ca.Function("riccati_step", [Pp, data], [L.value.join(P=(P_new + P_new.T) / 2, p=p_new),
                                                    L.policy.join(K=K, sigma=sigma, Huu=Huu)])


@functools.lru_cache(maxsize=16)
def _riccati_sweep(n, m):
    return Sweep(riccati_step(n, m), accumulate=True)


def _forward_step(n, m):
    x = ca.SX.sym("x", n)
    layout = Layout(A=(n, n), B=(n, m), K=(m, n), sigma=(m,), c=(n,))
    data = ca.SX.sym("data", layout.size)
    d = layout.split(data)
    u = d["K"] @ x + d["sigma"]
    return ca.Function("lqr_forward_step", [x, data], [d["A"] @ x + d["B"] @ u + d["c"], u])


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
    L = stage_layouts(n, m)
    data = L.stage.pack((steps,), **{k: v[::-1] for k, v in dict(A=A, B=B, Q=Q, R=R, S=S, q=q, r=r, c=c).items()})
    Pp, policy = _riccati_sweep(n, m)(L.value.pack(P=QT, p=qT), data)
    values, policy = L.value.view(Pp[::-1]), L.policy.view(policy[::-1])
    P = np.concatenate([values["P"], QT[None]], axis=0)
    p = np.concatenate([values["p"], qT[None]], axis=0)
    K, sigma, Huu = policy["K"], policy["sigma"].copy(), policy["Huu"]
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


# --------------------------------------------------------------------------
# Box bounds on a single input: active sets of Riccati passes.
# --------------------------------------------------------------------------
#
# The affine LQR of the module docstring with one input (m = 1) and bounds ``lo_t <= u_t <= hi_t``, over
# ``H`` stages with the terminal value ``1/2 x' P_H x + p_H' x``: a strictly convex QP (where ``R + B' P B``
# stays positive) whose solution is one Riccati pass with the inputs of its active set fixed at their bounds
# (``riccati_stage(fixed=...)``). The multiplier of a fixed input is the gradient of the cost in it,
# ``mu_t = R_t u_t + S_t x_t + r_t + B_t' lam_{t+1}`` with the costate ``lam_t = P_t x_t + p_t``; the solution
# is optimal when the free inputs hold their bounds and ``mu_t >= 0`` at a lower bound, ``<= 0`` at an upper.
#
# A pass (``BoxPass``: a backward and a forward scan of one stage function each, so that no horizon compiles
# a kernel of its own) solves the stages with a given active set and returns the next one of the
# primal-dual active-set method: ``y_t = u_t - mu_t / Huu_t`` below ``lo_t``, at the lower bound; above
# ``hi_t``, at the upper; else free. The set that a pass returns unchanged is the solution (then every
# ``y_t`` is in its bounds, and the natural residual ``|u - clip(y, lo, hi)|`` is zero). From a good guess
# (the unconstrained solution's violations) that takes two or three passes, each ``O(H)``. It may cycle on
# some problems: after ``PDAS_PASSES`` the primal active-set method takes over from there (``BoxLQR``), one
# constraint in or out per pass, which terminates because every step lowers the cost.

PDAS_PASSES = 12  # primal-dual passes before the primal active-set method takes over
ACTIVE = ("active_lo", "active_hi")  # the pass's inputs that hold the active set (0/1 per stage)


class BoxLayouts(NamedTuple):
    """The flat per-stage vectors of the box-constrained passes (``n`` states, one input)."""

    lin: Layout  # the dynamics: A (n, n), B (n,), c (n,)
    weights: Layout  # the Hessian: Q (n, n), S (n,), R
    grad: Layout  # the gradient: q (n,), r
    value: Layout  # a value function: P (n, n), p (n,)
    policy: Layout  # K (n,), sigma, Huu


@functools.lru_cache(maxsize=4)
def box_layouts(n):
    return BoxLayouts(Layout(A=(n, n), B=(n,), c=(n,)), Layout(Q=(n, n), S=(n,), R=()), Layout(q=(n,), r=()),
                      Layout(P=(n, n), p=(n,)), Layout(K=(n,), sigma=(), Huu=()))


@functools.lru_cache(maxsize=4)
def _box_backward(n):
    """``(V_next, lin, W, g, lo, hi, active_lo, active_hi) -> (V, policy)``: ``riccati_stage``, fixed or free."""
    L = box_layouts(n)
    V, lin, W, g = (ca.SX.sym(k, getattr(L, f).size) for k, f in (("V_next", "value"), ("lin", "lin"),
                                                                  ("W", "weights"), ("g", "grad")))
    lo, hi, alo, ahi = (ca.SX.sym(k) for k in ("lo", "hi", "active_lo", "active_hi"))
    v, d, w, gr = L.value.split(V), L.lin.split(lin), L.weights.split(W), L.grad.split(g)
    K, sigma, Huu, P, p = riccati_stage(v["P"], v["p"], d["A"], d["B"], w["Q"], w["R"], w["S"].T, gr["q"], gr["r"],
                                        d["c"], alo + ahi, alo * lo + ahi * hi)
    return ca.Function("box_backward", [V, lin, W, g, lo, hi, alo, ahi],
                       [L.value.join(P=(P + P.T) / 2, p=p), L.policy.join(K=K.T, sigma=sigma, Huu=Huu)],
                       ["V_next", "lin", "W", "g", "lo", "hi", "active_lo", "active_hi"], ["V", "policy"])


@functools.lru_cache(maxsize=4)
def _box_forward(n):
    """``(x, lin, W, g, policy, V_next, lo, hi, active_lo, active_hi) -> (x_next, u, mu, lam_next, next_lo,
    next_hi, changed, residual)`` of one stage (module comment above)."""
    L = box_layouts(n)
    x, lin, W, g = ca.SX.sym("x", n), ca.SX.sym("lin", L.lin.size), ca.SX.sym("W", L.weights.size), \
        ca.SX.sym("g", L.grad.size)
    pol, Vn = ca.SX.sym("policy", L.policy.size), ca.SX.sym("V_next", L.value.size)
    lo, hi, alo, ahi = (ca.SX.sym(k) for k in ("lo", "hi", "active_lo", "active_hi"))
    d, w, gr, k, v = L.lin.split(lin), L.weights.split(W), L.grad.split(g), L.policy.split(pol), L.value.split(Vn)
    u = k["K"].T @ x + k["sigma"]
    x_next = d["A"] @ x + d["B"] * u + d["c"]
    lam = v["P"] @ x_next + v["p"]
    mu = (alo + ahi) * (w["R"] * u + w["S"].T @ x + gr["r"] + d["B"].T @ lam)
    y = u - mu / k["Huu"]
    nlo, nhi = y < lo, y > hi
    outputs = [x_next, u, mu, lam, nlo, nhi, ca.fabs(nlo - alo) + ca.fabs(nhi - ahi),
               ca.fabs(u - ca.fmin(ca.fmax(y, lo), hi))]
    return ca.Function("box_forward", [x, lin, W, g, pol, Vn, lo, hi, alo, ahi], outputs,
                       ["x", "lin", "W", "g", "policy", "V_next", "lo", "hi", "active_lo", "active_hi"],
                       ["x_next", "u", "mu", "lam", "next_lo", "next_hi", "changed", "residual"])


class BoxPass:
    """One pass of the box-constrained LQR over ``horizon`` stages (module comment) on flat buffers by name, one
    row per stage: inputs ``lin (H, 24)``, ``W (H, 21)``, ``g (H, 5)`` (``box_layouts``, for ``n = 4``), ``V_end
    (20)`` the terminal ``[P_H, p_H]``, ``x0 (n)``, ``lo``, ``hi``, ``active_lo``, ``active_hi`` ``(H,)``; outputs
    ``x (H+1, n)``, ``u``, ``mu`` (zero where free), ``lam (H, n)`` (``lam_1 .. lam_H``), ``next_lo``, ``next_hi``,
    ``changed`` (nonzero where the set changed) and ``residual`` (the natural residuals). A backward scan of
    ``_box_backward`` and a forward one of ``_box_forward`` (``flexlink.base.scan``, compiled once for every H)
    share them."""

    def __init__(self, n, horizon, lengths=LENGTHS):  # lengths: the scans' chunks (flexlink.base.scan)
        self.horizon = horizon
        self._back = back = Scan(_box_backward(n), horizon, True, lengths)
        self._fwd = fwd = Scan(_box_forward(n), horizon, False, lengths)
        for name in ("lin", "W", "g", "lo", "hi") + ACTIVE:  # the stage data that both scans read
            fwd.bind(name, back.input(name))
        fwd.bind("policy", back.output("policy"))
        fwd.bind("V_next", back.carry, offset=1)  # stage t's V_{t+1}; row H is V_end
        self._out = dict(x=fwd.carry, **{k: fwd.output(k) for k in ("u", "mu", "lam", "next_lo", "next_hi",
                                                                     "changed", "residual")})

    def input(self, name):
        """The flat buffer of the input ``name`` (write into it)."""
        edge = {"V_end": self._back, "x0": self._fwd}.get(name)  # the scans' initial carries
        return self._back.input(name) if edge is None else edge.initial

    def output(self, name):
        """The flat buffer of the output ``name`` (overwritten by each pass)."""
        return self._out[name]

    def bind_input(self, name, array):
        """Let the input ``name`` read ``array`` (flat, C-contiguous float64, no copy); returns it."""
        if name in ("V_end", "x0"):
            return (self._back if name == "V_end" else self._fwd).bind_initial(array)
        return self._fwd.bind(name, self._back.bind(name, array))

    def evaluate(self):
        """One pass on the bound buffers (``status``: CasADi's return code of it)."""
        self._back.evaluate()
        self._fwd.evaluate()

    def status(self):
        return self._back.status() or self._fwd.status()


class BoxSolution(NamedTuple):
    """A solve of ``BoxLQR``: views of the buffers of the pass that holds it (valid until the next solve)."""

    x: np.ndarray  # (H+1, n) flat
    u: np.ndarray  # (H,)
    mu: np.ndarray  # (H,) the bounds' multipliers as the gradient in u: >= 0 at a lower bound, <= 0 at an upper
    lam: np.ndarray  # (H, n) flat: the costates lam_1 .. lam_H
    active_lo: np.ndarray  # (H,) 1 where the lower bound is active
    active_hi: np.ndarray  # (H,)
    kkt: float  # the largest natural residual |u - clip(u - mu / Huu, lo, hi)| (0 at the solution)
    passes: int  # Riccati passes spent
    converged: bool  # whether the active set settled (else: the primal method's budget ran out)


class BoxLQR:
    """The box-constrained LQR on a ``BoxPass`` ``kernel``: write the data through ``input(name)`` (or
    ``bind_input(name, array)``), then ``solve``. One pass's buffers serve every pass."""

    def __init__(self, kernel, pdas_passes=PDAS_PASSES):
        self._k = k = kernel
        self.pdas_passes = pdas_passes
        # its buffers asked for once (a step is short); the solution is a view of the output buffers
        self._active = tuple(k.input(name) for name in ACTIVE)
        self._next = (k.output("next_lo"), k.output("next_hi"))
        self._changed, self._residual = k.output("changed"), k.output("residual")
        self._view = BoxSolution(*(k.output(name) for name in ("x", "u", "mu", "lam")), *self._active, 0.0, 0, True)
        self._lo, self._hi = k.input("lo"), k.input("hi")

    def input(self, name):
        """The buffer of the data input ``name``."""
        return self._k.input(name)

    def bind_input(self, name, array):
        """Let the data input ``name`` read ``array`` (C-contiguous float64, no copy), as ``Buffered`` does."""
        return self._k.bind_input(name, array)

    def solve_from(self, free, previous=None):
        """``solve`` from the bounds that the unconstrained inputs ``free (H,)`` pass (the written ``lo``, ``hi``),
        together with ``previous (2, H)``, an active set ``[lo; hi]`` known to be close (the last step's,
        shifted: ``shifted_active``); where the two disagree, ``free``'s violation wins."""
        lo, hi = free < self._lo, free > self._hi
        if previous is not None:
            lo, hi = lo | ((previous[0] > 0) & ~hi), hi | ((previous[1] > 0) & ~lo)
        return self.solve(lo, hi)

    def solve(self, start_lo, start_hi):
        """Solve from the guess of the active set ``start_lo``, ``start_hi`` ``(H,)`` (0/1): primal-dual passes,
        then the primal active-set method if they did not settle. Returns ``BoxSolution``."""
        (alo, ahi), (nlo, nhi) = self._active, self._next
        alo[:], ahi[:] = start_lo, start_hi
        for passes in range(1, self.pdas_passes + 1):
            self._k.evaluate()
            if not np.count_nonzero(self._changed):
                return self._view._replace(kkt=float(self._residual.max()), passes=passes)
            if passes < self.pdas_passes:
                np.copyto(alo, nlo)
                np.copyto(ahi, nhi)
        return self._primal(self.pdas_passes)

    def _primal(self, passes):
        """The primal active-set method from the last pass's solution clipped to the bounds: each pass solves
        the stages with the working set fixed; a step that leaves the bounds stops at the first and adds it, a
        feasible one drops the bound whose multiplier has the wrong sign the most. At most ``3 H + 50``
        passes."""
        lo, hi = self._lo, self._hi
        W_lo, W_hi = self._active  # the working set, as the kernel's active set
        u = np.clip(self._view.u, lo, hi)
        W_lo[:], W_hi[:] = u <= lo, u >= hi
        for _ in range(3 * len(u) + 50):
            self._k.evaluate()
            passes += 1
            target, free = self._view.u, (W_lo + W_hi) == 0
            out_lo, out_hi = free & (target < lo), free & (target > hi)
            if out_lo.any() or out_hi.any():  # stop at the first bound on the way and add it
                step = target - u
                ratio = np.full(len(u), np.inf)
                ratio[out_lo] = (lo - u)[out_lo] / step[out_lo]
                ratio[out_hi] = (hi - u)[out_hi] / step[out_hi]
                j = int(np.argmin(ratio))
                u += ratio[j] * np.where(free, step, 0.0)
                (W_lo if out_lo[j] else W_hi)[j] = 1.0
                u[j] = lo[j] if out_lo[j] else hi[j]
                continue
            u[:] = target
            mu = self._view.mu
            wrong = np.where(W_lo > 0, -mu, np.where(W_hi > 0, mu, 0.0))
            j = int(np.argmax(wrong))
            if wrong[j] <= 1e-13 * max(1.0, np.abs(mu).max()):
                break
            W_lo[j] = W_hi[j] = 0.0
        else:
            return self._view._replace(kkt=float(self._residual.max()), passes=passes, converged=False)
        return self._view._replace(kkt=float(self._residual.max()), passes=passes)


def shifted_active(active):
    """Active sets ``(..., 2, H)`` (``[lo; hi]`` per stage) one stage on, the last stage free: the guess for the
    next step's window; ``None`` stays ``None``."""
    if active is None:
        return None
    out = np.zeros_like(active)
    out[..., :-1] = active[..., 1:]
    return out


def solve_box_lqr(A, B, W, g, P, p, x0, lo, hi, c=None):
    """The box-constrained LQR of one input: ``A (H, n, n)``, ``B (H, n)``, ``W (H, n n + n + 1)`` the stages'
    ``[Q, S, R]``, ``g (H, n + 1)`` their ``[q, r]``, ``P (n, n)``, ``p (n,)`` the terminal value, ``x0 (n,)``,
    ``lo``, ``hi`` ``(H,)``, ``c (H, n)`` the drifts (default 0). Starts from the empty active set (its first
    pass is the unconstrained solution). Returns ``BoxSolution`` with copies of the arrays."""
    A = np.asarray(A, dtype=float)
    H, n = A.shape[0], A.shape[1]
    L = box_layouts(n)
    solver = BoxLQR(BoxPass(n, H))
    lin = L.lin.pack((H,), A=A, B=B, c=0.0 if c is None else c)
    for name, value in (("lin", lin), ("W", W), ("g", g), ("V_end", L.value.pack(P=P, p=p)), ("x0", x0),
                        ("lo", lo), ("hi", hi)):
        solver.input(name)[:] = np.ravel(value)
    sol = solver.solve(np.zeros(H), np.zeros(H))  # the first pass: the unconstrained solution's violations
    return sol._replace(**{k: getattr(sol, k).copy() for k in ("x", "u", "mu", "lam", "active_lo", "active_hi")})
