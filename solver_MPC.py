"""Linear time-varying MPC on the error dynamics (Task 4).

At step ``t`` with the measured error ``dx0 = x_t - x_opt_t``, over the window
``tau = t .. t+H-1`` (``H`` the horizon)::

    minimize  sum_{i=0}^{H-1} 1/2 (dx_i' Q dx_i + R du_i^2) + 1/2 dx_H' P_t dx_H
    subject to dx_{i+1} = A_{t+i} dx_i + B_{t+i} du_i,   dx_0 = dx0,
               u_min <= u_opt_{t+i} + du_i <= u_max,

and only ``du_0`` is applied. Past the end of the trajectory the window is
padded with the final equilibrium: its Jacobians and torque.

Terminal weight ``P_t`` (``terminal``): ``"cost-to-go"`` (default), ``P_{t+H}``
of the unconstrained tracking problem with the MPC's own ``Q`` and ``R`` along
the nominal (the Riccati recursion backward from the DARE solution at the final
equilibrium), so that the first move equals the TV-LQR with the same weights
wherever no bound is active; ``"Q"``, ``QT`` (default ``Q``), the report's code,
whose 0.125 s window cannot see the slow elastic mode (Set 1 settles in 24 s,
Sets 2 and 3 do not settle with their own weights and diverge with Set 1's); ``"dare"``, the DARE
solution for every window.

Fast path: the window's unconstrained minimizer ``dU = G_t dx0`` is its
finite-horizon LQR policy rolled out over the window; ``window_gains`` computes
``G_t`` of every window before the loop (``O(steps H)``). The QP is convex, so
when ``G_t dx0`` satisfies every bound of the window it *is* the solution.
Otherwise the window's QP is solved by one of two paths (``solver``):

- ``"riccati"``: the stage-wise QP by active sets of Riccati passes
  (``ltv_solver_LQR.BoxLQR``, each pass ``O(H)``), from the violations of
  ``G_t dx0`` and the loop's last active set, shifted; checked by its natural
  residual.
- a CasADi conic plugin (``CONIC``, DAQP first) on the condensed QP in
  ``dU (H,)``, ``min 1/2 dU' Hq_t dU + (F_t dx0)' dU, lb_t <= dU <= ub_t``
  (``condense``, a block of windows where a bound is first active: ``O(H^3)``),
  checked by its status and bounds.

``"auto"`` (the default) takes the Riccati passes from ``RICCATI_FROM_H`` on
and DAQP below (``benchmarks/bench_mpc_scaling.py`` measures both). On a
failure the step applies the fallback TV-LQR correction clipped to the bounds
and counts a fallback. The controller acts on a batch of ``n`` errors at once
(``dx (n, 4)``), so that many closed loops (the robustness trials) advance
together and the QP runs only for those whose window has an active bound.
"""

import functools
import hashlib
from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import NX
from flexlink.base.errors import InputError
from flexlink.base.fastcall import Buffered, Sweep
from ltv_solver_LQR import BoxLQR, BoxPass, box_layouts, dare, riccati_step, shifted_active, solve_lqr, stage_layouts

TERMINALS = ("cost-to-go", "Q", "dare")  # the terminal weights of the module docstring
CONIC = ("daqp", "qpoases", "osqp", "proxqp")  # CasADi conic plugins on the condensed QP
RICCATI = "riccati"  # the window's QP by active sets of Riccati passes (ltv_solver_LQR.BoxLQR)
AUTO = "auto"  # RICCATI from RICCATI_FROM_H on, DAQP on the condensed QP below
QP_SOLVERS = (AUTO, RICCATI) + CONIC
RICCATI_FROM_H = 1  # the crossover of the two paths (benchmarks/bench_mpc_scaling.py)
QP_OPTIONS = {
    "daqp": {"daqp": {"primal_tol": 1e-10}},
    "qpoases": {"printLevel": "none"},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True}},
    "proxqp": {},
}
BOUND_TOL = 1e-7  # [N m] a solution outside the bounds by more than this is a failure (the applied torque is clipped)
STATUS_OK, STATUS_SOLVER, STATUS_INVALID = 0, 1, 2
PATH_UNCONSTRAINED, PATH_QP = 0, 1  # how a step was solved
CONDENSE_BLOCK = 64  # windows condensed together when a bound is first active (fewer for long horizons)
CONDENSE_BYTES = 2**28  # the largest condensed block kept [bytes]: its Hessians are H x H each
CONDENSE_FLOPS = 2e8  # the most work of one block: condensing a window takes about 4 H^3 operations
BYTES_PER_DOUBLE = 8


def condense_block(horizon):
    """How many windows are condensed at once: ``CONDENSE_BLOCK``, fewer when their Hessians would pass
    ``CONDENSE_BYTES`` or their work ``CONDENSE_FLOPS`` (a long horizon), and at least one."""
    H = horizon
    return int(max(1, min(CONDENSE_BLOCK, CONDENSE_BYTES // (BYTES_PER_DOUBLE * 4 * H * H),
                          CONDENSE_FLOPS // (4 * H**3))))


class Condensed(NamedTuple):
    """The condensed QPs of every step. ``steps`` steps, horizon ``H``."""

    Hq: np.ndarray  # (steps, H, H) Hessians
    F: np.ndarray  # (steps, H, 4) linear terms: g = F dx0
    lb: np.ndarray  # (steps, H) lower bounds on dU
    ub: np.ndarray  # (steps, H) upper bounds on dU
    G: np.ndarray  # (steps, H, 4) the unconstrained minimizer dU = G dx0 (None unless asked for)


def memory_estimate(steps, horizon, solver=AUTO):
    """An upper bound of the bytes that the MPC of ``steps`` windows of ``horizon`` allocates: per window the
    unconstrained gains ``G``, ``[G; -G]``, the bounds, the window Riccati's gains and temporaries (``26 H``
    doubles), and the QP's data: the Riccati passes' stages and buffers (``24`` doubles a step, ``350`` a
    stage), or a conic plugin's condensed block (``condense_block(H)`` windows of ``H x H`` matrices) and data."""
    H = horizon
    per_window = 26 * H + 4 * NX * NX
    if qp_path(solver, H) == RICCATI:  # the stages of the extended trajectory, a pass's buffers and work memory
        qp = 24 * (steps + H) + 350 * H
    else:
        qp = condense_block(H) * (5 * H * H + 24 * NX * H) + 12 * H * H + 64 * NX * H
    # (the gains of earlier MPCs of the run, kept for the next ones: at most GAINS_CACHE_BYTES)
    return BYTES_PER_DOUBLE * (steps * per_window + qp) + GAINS_CACHE_BYTES


def terminal_weights(A, B, Q, R, horizon, terminal, A_pad, B_pad, QT=None, P=None):
    """The terminal weight of every window, ``(steps, 4, 4)``, for ``terminal`` (module docstring).

    ``P (steps+1, 4, 4)``: the cost-to-go of the TV-LQR with these weights ending in the DARE
    solution at ``(A_pad, B_pad)``, when the caller has it already (else computed here).
    """
    steps = A.shape[0]
    if terminal == "Q":
        W = np.asarray(Q if QT is None else QT, dtype=float)
        return np.broadcast_to(W, (steps, NX, NX))
    P_inf = dare(A_pad, B_pad, Q, [[R]])[0] if P is None else P[-1]
    if terminal == "dare":
        return np.broadcast_to(P_inf, (steps, NX, NX))
    if P is None:
        P = solve_lqr(A, B, Q, [[R]], P_inf).P  # (steps+1, 4, 4), P[steps] = P_inf
    ends = np.minimum(np.arange(steps) + horizon, steps)
    return P[ends]


def _extended(A, B, u_nom, horizon, A_pad, B_pad, u_pad):
    """The trajectory's ``A``, ``B`` (``B`` as ``(., 4)``) and ``u_nom`` followed by ``horizon`` samples of
    the final equilibrium, so that every window ``t .. t+H-1`` is a slice."""
    H = horizon
    A_ext = np.concatenate([A, np.broadcast_to(A_pad, (H, NX, NX))])
    B_ext = np.concatenate([B[:, :, 0], np.broadcast_to(B_pad[:, 0], (H, NX))])
    return A_ext, B_ext, np.concatenate([u_nom, np.full(H, u_pad)])


@functools.lru_cache(maxsize=1)
def _window_sweep():
    """The Riccati step of ``ltv_solver_LQR`` mapped over the windows (one stage of each per call)."""
    return Sweep(riccati_step(NX, 1))


def window_gains(A_ext, B_ext, Q, R, QT, horizon, steps):
    """The unconstrained minimizer of every window: ``G (steps, H, 4)`` with ``dU = G_t dx0``.

    The window ``t`` is the LQR over ``A_ext[t:t+H]``, ``B_ext[t:t+H]`` with
    stage weights ``Q``, ``R`` and terminal weight ``QT[t]``; its policy
    ``du_i = K_{t,i} dx_i`` (the backward Riccati step ``riccati_step``, all
    windows at once), rolled out from ``dx0``, gives ``dU``.
    """
    H, L = horizon, stage_layouts(NX, 1)
    Pp = L.value.pack((steps,), P=QT)
    data = L.stage.pack((steps,), Q=Q, R=R)
    stage = L.stage.view(data)
    K = np.empty((H, steps, NX))
    sweep = _window_sweep()
    Pp_next, policy = np.empty_like(Pp), np.empty((steps, L.policy.size))  # written in place by each sweep
    gain = L.policy.view(policy)["K"][:, 0]
    for i in reversed(range(H)):
        stage["A"][:] = A_ext[i : i + steps]
        stage["B"][:, :, 0] = B_ext[i : i + steps]
        sweep(Pp, data, out=[Pp_next, policy])
        Pp, Pp_next = Pp_next, Pp
        K[i] = gain
    G = np.empty((steps, H, NX))
    Phi = np.broadcast_to(np.eye(NX), (steps, NX, NX)).copy()  # dx_i = Phi_i dx0 in closed loop
    BK, Acl, Phi_next = np.empty_like(Phi), np.empty_like(Phi), np.empty_like(Phi)  # the same operations, in place
    for i in range(H):
        G[:, i] = np.einsum("tj,tjk->tk", K[i], Phi)
        np.multiply(B_ext[i : i + steps][:, :, None], K[i][:, None, :], out=BK)
        np.add(A_ext[i : i + steps], BK, out=Acl)
        np.matmul(Acl, Phi, out=Phi_next)
        Phi, Phi_next = Phi_next, Phi
    return G


_GAINS = {}  # content key -> {"G": the windows' gains of a recent MPC, "GG": [G; -G]}: the MPCs of a run share them
GAINS_CACHE_BYTES = 96 * 2**20


def _shared_window_gains(A_ext, B_ext, Q, R, QT, horizon, steps):
    """``window_gains``, computed once for the same data (its content, hashed): several MPCs of a run (the
    task's, the trials', the scenarios') differ in their bounds only. Returns the cache's entry, whose
    read-only ``G`` is shared (and ``GG``, once built)."""
    digest = hashlib.sha256(repr((float(R), int(horizon), int(steps))).encode())
    for a in (A_ext, B_ext, Q, QT):
        digest.update(np.ascontiguousarray(a, dtype=float).tobytes())
    key = digest.hexdigest()
    if key not in _GAINS:
        G = window_gains(A_ext, B_ext, Q, R, QT, horizon, steps)
        G.flags.writeable = False
        while _GAINS and sum(_bytes(e) for e in _GAINS.values()) + 3 * G.nbytes > GAINS_CACHE_BYTES:
            _GAINS.pop(next(iter(_GAINS)))  # the oldest first
        _GAINS[key] = {"G": G, "GG": None}
    return _GAINS[key]


def _bytes(entry):
    return sum(a.nbytes for a in entry.values() if a is not None)


def _stacked(entry):
    """``[G; -G]`` ``(steps, 2H, 4)`` of a cache entry, built in place on first use (read-only)."""
    if entry["GG"] is None:
        G = entry["G"]
        H = G.shape[1]
        GG = np.empty((G.shape[0], 2 * H, NX))
        GG[:, :H] = G
        np.negative(G, out=GG[:, H:])
        GG.flags.writeable = False
        entry["GG"] = GG
    return entry["GG"]


def condense(A, B, u_nom, Q, R, QT, horizon, u_min, u_max, A_pad, B_pad, u_pad, windows=None, gains=False):
    """Condensed QP data of the windows that start at ``windows`` (default all), vectorized over them.

    ``A (steps, 4, 4)``, ``B (steps, 4, 1)``, ``u_nom (steps,)`` along the trajectory;
    ``QT`` the terminal weight, ``(4, 4)`` for all windows or ``(steps, 4, 4)``
    per window; ``A_pad (4, 4)``, ``B_pad (4, 1)``, ``u_pad`` the final
    equilibrium that pads windows running past ``steps``. Returns ``Condensed``
    with one row per window of ``windows``; its unconstrained minimizer ``G`` only with ``gains`` (a dense
    solve per window, which the QP does not need).
    """
    steps = A.shape[0]
    H = horizon
    starts = np.arange(steps) if windows is None else np.atleast_1d(np.asarray(windows))
    n = len(starts)
    QT = np.broadcast_to(np.asarray(QT, dtype=float), (steps, NX, NX))[starts]
    A_ext, B_ext, u_ext = _extended(A, B, u_nom, H, A_pad, B_pad, u_pad)
    S = np.zeros((n, NX, H))  # sensitivity of dx_i to dU
    Phi = np.broadcast_to(np.eye(NX), (n, NX, NX)).copy()  # sensitivity of dx_i to dx0
    Hq = np.broadcast_to(R * np.eye(H), (n, H, H)).copy()
    F = np.zeros((n, H, NX))
    for i in range(H):
        Ai = A_ext[starts + i]
        S = Ai @ S
        S[:, :, i] += B_ext[starts + i]
        Phi = Ai @ Phi
        W = QT if i == H - 1 else Q
        SW = S.transpose(0, 2, 1) @ W
        Hq += SW @ S
        F += SW @ Phi
    Hq = (Hq + Hq.transpose(0, 2, 1)) / 2
    G = -np.linalg.solve(Hq, F) if gains else None  # the QP needs Hq and F only
    rows = starts[:, None] + np.arange(H)[None, :]
    return Condensed(Hq=Hq, F=F, lb=u_min - u_ext[rows], ub=u_max - u_ext[rows], G=G)


def qp_path(solver, horizon):
    """The path of ``solver`` at ``horizon``: ``RICCATI`` or a conic plugin (``"auto"`` resolved by H)."""
    if solver == AUTO:
        return RICCATI if horizon >= RICCATI_FROM_H else CONIC[0]
    return solver


class LTVMPC:
    """Receding-horizon controller on the error dynamics: ``mpc(t, dx) -> (u_t, status)``.

    Parameters
    ----------
    A, B : (steps, 4, 4), (steps, 4, 1) Jacobians along the nominal.
    u_nom : (steps,) nominal torques [N m].
    Q : (4, 4); R : float; horizon : int >= 1.
    u_min, u_max : torque bounds [N m], ``u_min < u_max``.
    A_pad, B_pad, u_pad : the final equilibrium's Jacobians and torque.
    fallback_K : (steps, 1, 4) TV-LQR gains used when the QP fails.
    terminal : ``"cost-to-go"`` (default), ``"Q"`` or ``"dare"`` (module docstring).
    QT : (4, 4) terminal weight of ``terminal="Q"`` (default ``Q``).
    cost_to_go : (steps+1, 4, 4) the Riccati matrices of the TV-LQR whose gains are ``fallback_K``,
        when the caller has them (``terminal_weights``' ``P``); computed when not given.
    solver : one of ``QP_SOLVERS`` (module docstring); ``solver_name`` is the path it takes.
    solver_options : extra options for a conic plugin.

    Calling it with ``dx (4,)`` returns a float torque and an int status;
    with ``dx (n, 4)``, arrays ``(n,)``. The counters ``steps_unconstrained``,
    ``steps_qp`` and ``fallbacks`` add up the calls (per closed loop).
    """

    def __init__(self, A, B, u_nom, Q, R, horizon, u_min, u_max, A_pad, B_pad, u_pad, fallback_K,
                 terminal="cost-to-go", QT=None, solver=AUTO, solver_options=None, cost_to_go=None):
        _check_arguments(horizon, u_min, u_max, terminal, solver, R)
        Q = np.asarray(Q, dtype=float)
        self.horizon, self.u_min, self.u_max, self.terminal = int(horizon), float(u_min), float(u_max), terminal
        self.A_pad, self.B_pad = np.asarray(A_pad, dtype=float), np.asarray(B_pad, dtype=float)
        self.QT = terminal_weights(A, B, Q, float(R), self.horizon, terminal, self.A_pad, self.B_pad, QT,
                                   cost_to_go)
        u_nom = np.asarray(u_nom, dtype=float)
        H, steps = self.horizon, A.shape[0]
        self._problem = (np.asarray(A, dtype=float), np.asarray(B, dtype=float), u_nom, Q, float(R), u_pad)
        A_ext, B_ext, u_ext = _extended(*self._problem[:3], H, self.A_pad, self.B_pad, u_pad)
        self._gains = _shared_window_gains(A_ext, B_ext, Q, float(R), self.QT, H, steps)
        self.G = self._gains["G"]  # (steps, H, 4), read-only
        windows = np.arange(steps)[:, None] + np.arange(H)[None, :]
        self.lb, self.ub = self.u_min - u_ext[windows], self.u_max - u_ext[windows]  # (steps, H) bounds on dU
        self._windows = {}  # t -> (Hq, F) of that window, built when a bound is first active there
        self._lo = self.lb - BOUND_TOL
        self._hi = self.ub + BOUND_TOL
        self._single = None  # the one-loop test of the window's bounds (_one), built on its first use
        self.fallback_K = np.asarray(fallback_K, dtype=float).reshape(-1, NX)
        self.u_nom = np.concatenate([u_nom, [u_pad]])
        self.reset()
        self.solver_name = qp_path(solver, H)
        if self.solver_name == RICCATI:
            self._build_riccati(A_ext, B_ext, Q, float(R))
        else:
            self._build_conic(solver_options)

    def _build_riccati(self, A_ext, B_ext, Q, R):
        """The box-constrained LQR on its buffers: the window's stages are rows of ``_lin`` (zero drifts)."""
        L, H = box_layouts(NX), self.horizon
        self._lin = L.lin.pack((len(A_ext),), A=A_ext, B=B_ext)
        self._box = BoxLQR(BoxPass(NX, H))
        self._box.input("W")[:] = np.tile(L.weights.pack(Q=Q, R=R), H)
        self._box.input("g")[:] = 0.0
        self._box_in = tuple(self._box.input(k) for k in ("lin", "V_end", "x0", "lo", "hi"))

    def _build_conic(self, solver_options):
        """The conic plugin on the condensed QP, built once on its buffers."""
        H, solver = self.horizon, self.solver_name
        opts = dict(QP_OPTIONS[solver], error_on_fail=False)
        opts.update(solver_options or {})
        self.solver = ca.conic("mpc_qp", solver, {"h": ca.Sparsity.dense(H, H), "a": ca.Sparsity(0, H)}, opts)
        self._qp = Buffered(self.solver)
        self._h, self._g = self._qp.input("h"), self._qp.input("g")
        self._lbx, self._ubx, self._x0 = self._qp.input("lbx"), self._qp.input("ubx"), self._qp.input("x0")
        self._dU = self._qp.output("x")

    def reset(self):
        """Zero the counters and forget the loops' last active sets (before a new closed loop)."""
        self.fallbacks = 0
        self.steps_unconstrained = 0
        self.steps_qp = 0
        self.paths = np.zeros(self.lb.shape[0], dtype=int)  # one loop's path per step (PATH_UNCONSTRAINED, PATH_QP)
        self._warm = None  # (t, active (n, 2, H)): the active sets of the loops' QPs at step t - 1 (or zeros)

    def keep(self, mask):
        """Keep only the loops ``mask`` of a batch (``loop.simulate`` drops the diverged ones)."""
        if self._warm is not None:
            self._warm = (self._warm[0], self._warm[1][mask])

    def _previous(self, t, n):
        """The loops' active sets of step ``t - 1`` shifted to step ``t`` (the Riccati passes' guess), or None."""
        if self._warm is None or self._warm[0] != t or len(self._warm[1]) != n:
            return None
        return shifted_active(self._warm[1])

    def window(self, t):
        """The condensed QP of the window at step ``t``: ``(Hq (H, H), F (H, 4))``.

        Built on first use together with the next ``condense_block(H) - 1`` windows (bounds tend to stay
        active for a while, and condensing a block costs about as much as one window). Only the last block
        is kept: the closed loops advance in time, so the memory stays that of one block.
        """
        if t not in self._windows:
            A, B, u_nom, Q, R, u_pad = self._problem
            block = np.arange(t, min(t + condense_block(self.horizon), A.shape[0]))
            qp = condense(A, B, u_nom, Q, R, self.QT, self.horizon, self.u_min, self.u_max, self.A_pad,
                          self.B_pad, u_pad, windows=block)
            self._windows = {int(s): (qp.Hq[i], qp.F[i]) for i, s in enumerate(block)}
        return self._windows[t]

    def solve_qp(self, t, dx, shift=0.0, warm=None):
        """The QP of step ``t`` for the error ``dx (4,)``: ``dU (H,)`` and the status (0 = solved).

        ``shift`` moves both bounds (the offset-free controller's disturbance estimate); ``warm`` is a conic
        solver's initial guess (default 0).
        """
        if self.solver_name == RICCATI:
            return self._riccati(t, dx, shift, self.G[t] @ dx)
        Hq, F = self.window(t)
        self._h[:] = Hq.ravel()  # symmetric: row- and column-major agree
        self._g[:] = F @ dx
        self._lbx[:] = self.lb[t] + shift
        self._ubx[:] = self.ub[t] + shift
        self._x0[:] = 0.0 if warm is None else warm
        code = self._qp.evaluate()
        dU = self._dU.copy()
        if code != 0 or not self._qp.stats()["success"]:
            return dU, STATUS_SOLVER
        valid = np.all(np.isfinite(dU) & (dU >= self._lbx - BOUND_TOL) & (dU <= self._ubx + BOUND_TOL))
        return dU, STATUS_OK if valid else STATUS_INVALID

    def _riccati(self, t, dx, shift, free, previous=None, active=None):
        """``solve_qp`` by the Riccati passes, from the violations of the unconstrained ``free (H,)`` and the
        active set ``previous (2, H)``; writes the solution's active set into ``active (2, H)``."""
        lin, V, x0, lo, hi = self._box_in
        H = self.horizon
        lin[:] = self._lin[t : t + H].ravel()
        V[: NX * NX], V[NX * NX :] = self.QT[t].ravel(), 0.0
        x0[:] = dx
        np.add(self.lb[t], shift, out=lo)
        np.add(self.ub[t], shift, out=hi)
        sol = self._box.solve_from(free, previous)
        dU = sol.u.copy()
        if active is not None:
            active[0], active[1] = sol.active_lo, sol.active_hi
        if not (sol.converged and np.isfinite(sol.kkt)):
            return dU, STATUS_SOLVER
        return dU, STATUS_OK if sol.kkt <= BOUND_TOL else STATUS_INVALID

    def solve_qps(self, t, dx, shift):
        """The QPs of step ``t`` for the errors ``dx (k, 4)`` and shifts ``shift (k,)``: ``dU (k, H)`` and the
        statuses ``(k,)``, one by one."""
        dU, status = np.empty((len(dx), self.horizon)), np.empty(len(dx), dtype=int)
        for i in range(len(dx)):
            dU[i], status[i] = self.solve_qp(t, dx[i], shift[i])
        return dU, status

    def __call__(self, t, dx, shift=None):
        """The applied torque at step ``t`` for the error ``dx`` (``(4,)`` or ``(n, 4)``), and the status.

        ``u_t = u_opt_t + du_0`` clipped to ``[u_min, u_max]`` (a clip of at
        most ``BOUND_TOL`` that removes rounding); on a failure the fallback
        TV-LQR correction is clipped instead and a fallback is counted.
        ``shift (n,)`` moves the bounds on ``du`` (``du`` is then the
        correction on top of ``u_opt - shift``; see ``tracking``'s offset-free mode).
        """
        if np.ndim(dx) == 1:
            return self._one(t, dx, shift)
        dx = np.atleast_2d(dx)
        n = dx.shape[0]
        dU = dx @ self.G[t].T  # (n, H)
        lo, hi = self._lo[t], self._hi[t]
        if shift is None:  # the bounds as they are (adding a zero shift would change nothing)
            shift = np.zeros(n)
            inside = ((dU >= lo) & (dU <= hi)).all(axis=1)
        else:
            shift = np.broadcast_to(np.asarray(shift, dtype=float), (n,))
            inside = ((dU >= lo + shift[:, None]) & (dU <= hi + shift[:, None])).all(axis=1)
        du = dU[:, 0].copy()
        status = np.zeros(n, dtype=int)
        n_inside = int(np.count_nonzero(inside))
        self.steps_unconstrained += n_inside
        previous, active = self._previous(t, n), np.zeros((n, 2, self.horizon)) if n_inside < n else None
        for i in np.flatnonzero(~inside):
            du[i], status[i] = self._constrained(t, dx[i], shift[i], dU[i], None if previous is None else previous[i],
                                                 active[i])
        self.steps_qp += n - n_inside
        self._warm = None if active is None else (t + 1, active)
        return np.clip(self.u_nom[t] - shift + du, self.u_min, self.u_max), status

    def _constrained(self, t, dx, shift, free, previous=None, active=None):
        """The first move of a step whose window needs its QP (``free``: its unconstrained minimizer; ``previous``,
        ``active``: ``_riccati``'s), and the status; the clipped fallback correction on a failure."""
        if self.solver_name == RICCATI:
            sol, status = self._riccati(t, dx, shift, free, previous, active)
        else:
            sol, status = self.solve_qp(t, dx, shift)
        if status == STATUS_OK:
            return float(sol[0]), status
        self.fallbacks += 1
        return float(self.fallback_K[t] @ dx), status

    def _single_test(self):
        """The window's bounds as one test for one loop: ``[G; -G] dx <= [ub; -lb] (+ BOUND_TOL)``, shifted by
        ``[s; -s]``: ``(GG (steps, 2H, 4), b (steps, 2H), sign (2H,))``, built on first use (for a long horizon
        they are tens of megabytes, which loops that run in batches never need; ``GG`` is shared)."""
        if self._single is None:
            H = self.horizon
            b = np.empty((self.G.shape[0], 2 * H))
            b[:, :H] = self._hi
            np.negative(self._lo, out=b[:, H:])
            self._single = (_stacked(self._gains), b, np.concatenate([np.ones(H), -np.ones(H)]))
        return self._single

    def _one(self, t, dx, shift):
        """``__call__`` for one loop: the unconstrained move when the window's bounds hold, else the QP."""
        s = 0.0 if shift is None else float(shift)
        GG, b, sign = self._single if self._single is not None else self._single_test()
        v = GG[t] @ dx
        inside = (v <= b[t]).all() if s == 0.0 else (v - s * sign <= b[t]).all()
        if inside:
            self.steps_unconstrained += 1
            du, status = float(v[0]), STATUS_OK
            self._warm = None
        else:
            self.steps_qp += 1
            self.paths[t] = PATH_QP
            previous, active = self._previous(t, 1), np.zeros((1, 2, self.horizon))
            du, status = self._constrained(t, dx, s, v[: self.horizon], None if previous is None else previous[0],
                                           active[0])
            self._warm = (t + 1, active)
        u = self.u_nom[t] - s + du
        return min(max(u, self.u_min), self.u_max), status


def _check_arguments(horizon, u_min, u_max, terminal, solver, R):
    if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
        raise InputError(f"horizon must be an integer >= 1, got {horizon!r}")
    if not (np.isfinite(u_min) and np.isfinite(u_max)) or not u_min < u_max:
        raise InputError(f"u_min must be below u_max (both finite), got u_min = {u_min!r}, u_max = {u_max!r}")
    if terminal not in TERMINALS:
        raise InputError(f"terminal must be one of {', '.join(TERMINALS)}, got {terminal!r}")
    if solver not in QP_SOLVERS:
        raise InputError(f"solver must be one of {QP_SOLVERS}, got {solver!r}")
    if not (np.isfinite(R) and R > 0):
        raise InputError(f"R must be positive, got {R!r}")
