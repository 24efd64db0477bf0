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

One step of the real-time iteration, around the linearization point ``Zbar`` (the previous solution,
shifted by one step; ``nmpc_kernels`` for the notation and the kernels)::

    preparation (before x_t is known): shift, linearize (A_i, B_i, c_i = f(xbar_i, ubar_i) - xbar_{i+1}),
        the affine LQR of the deviations (backward, ``ltv_solver_LQR.riccati_stage``), and its closed
        loop rolled forward as an affine map of the initial deviation:  dZ = M [dx0; 1];
    feedback (once x_t is known): dx0 = x_t - xbar_0 (the initial-value embedding); dZ = M [dx0; 1] is
        the QP's solution when it satisfies every bound (the fast path); otherwise the window's QP, by
        the Riccati passes of ``ltv_solver_LQR.BoxLQR`` (``solver = "riccati"``, or ``"auto"`` from
        ``solver_MPC.RICCATI_FROM_H`` on) or condensed into a conic plugin (DAQP by default), each checked
        by its optimality residual.

The real-time iteration uses the Gauss-Newton Hessian (the cost's). ``sqp_iterations > 1`` solves the QP
again at the new iterate (no shift), with the exact Hessian of the Lagrangian and the last QP's
multipliers (Gauss-Newton where that QP would not be convex), until the applied torque moves by at most
``SQP_TOL`` or the iterations run out; the first QP of a step starts from the step before's multipliers.
``windows_converged`` counts the SQP steps whose whole window iterate also moved by at most ``SQP_TOL``.

The controller ``nmpc(t, dx, shift) -> (u, status)`` runs a batch of closed loops (``dx (n, 4)``), each
with its own previous solution, and one loop (``dx (4,)``) as a batch of one; ``keep(mask)`` drops loops of
a batch. The real-time iteration prepares a batch in one call of the compiled preparation (mapped over the
loops), the SQP steps each loop in turn.
"""

import time
from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import NX
from flexlink.base.errors import NumericalError
from flexlink.base.fastcall import Buffered, Sweep
from flexlink.solvers.nmpc_kernels import (
    STAGE,
    WEIGHTS,
    Feed,
    compiled_condense,
    compiled_kernels,
    extended_nominal,
    kernels,
    qp_path_function,
    ref_layout,
    reference_rows,
)
from ltv_solver_LQR import BoxLQR, BoxPass, shifted_active
from solver_MPC import (
    AUTO,
    BYTES_PER_DOUBLE,
    PATH_QP,
    PATH_UNCONSTRAINED,
    QP_OPTIONS,
    RICCATI,
    STATUS_INVALID,
    STATUS_OK,
    STATUS_SOLVER,
    qp_path,
)

KINDS = ("ltv", "nonlinear")  # the MPCs of Task 4: solver_MPC.LTVMPC and this module's NonlinearMPC
SQP_ITERATIONS = 1  # one QP a step: the real-time iteration
SQP_TOL = 1e-6  # converged SQP: stop when the applied torque moves by at most this [N m]
BATCH_CHUNKS = (64, 8)  # loops per call of the compiled batch kernels: blocks of 64, the rest by 8 ...
BATCH_PAD = 16  # ... unless a 64-block padded by at most this many loops does it in one call
HUU_FLOOR = 1e-9  # an exact-Hessian SQP iteration needs every Huu of its window above this (a convex QP)
KKT_TOL = 1e-8  # [N m] a QP solution whose optimality residual is above this is a failure
# the plugins' options on top of solver_MPC.QP_OPTIONS: ProxQP's default accuracy (1e-5) fails KKT_TOL
QP_ACCURACY = {"proxqp": {"proxqp": {"eps_abs": 1e-11, "eps_rel": 0.0}}}
QP_DATA = ("lin", "W", "g", "V_end")  # what a window's QP takes from its preparation (and lo, hi, x0)


def memory_estimate(steps, horizon, solver=AUTO):
    """Bytes of the NMPC's precomputed data for ``steps`` windows of ``horizon``: one reference row per
    step (``5 H + 25`` doubles), the nominal's extension, and a conic plugin's dense ``H x H`` data."""
    H = horizon
    qp = 0 if qp_path(solver, H) == RICCATI else 12 * H * H
    return BYTES_PER_DOUBLE * (steps * (ref_layout(H).size + NX * NX) + H * (NX + 1) + qp)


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


class _Solved(NamedTuple):
    """One loop's SQP step: its last preparation and QP, how the step was solved."""

    prep: dict  # the last preparation's outputs by name, (1, k) each
    dz: np.ndarray  # (nz + H) its QP's solution (and the inputs' negatives)
    path: int  # PATH_QP if any QP of the step needed the QP solver
    status: int  # the worst status of its QPs
    iterations: int  # QPs of the step
    lam_next: np.ndarray  # (4 H) the last QP's multipliers shifted by one stage, for the next step
    prep_s: float  # the time of the preparation before the measurement [s]
    active: np.ndarray  # (1, 2, H) the last QP's active set (None: no QP ran)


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
    solver, solver_options : the window QP's path (``solver_MPC.QP_SOLVERS``) and a conic plugin's options.

    ``prep_time_s`` and ``feedback_time_s`` ``(steps,)`` time each step's phases (the SQP iterations after the
    first count as feedback: they need the measurement), ``iterations (steps,)`` counts its QPs; the counters
    ``steps_unconstrained``, ``steps_qp``, ``fallbacks`` and ``paths`` are those of ``solver_MPC.LTVMPC``,
    ``windows_converged`` counts the SQP steps whose whole window iterate converged.
    """

    def __init__(self, model, x_nom, u_nom, Q, R, horizon, u_min, u_max, terminal_weights, gains, gain_end, u_pad,
                 sqp_iterations=SQP_ITERATIONS, terminal="cost-to-go", solver=AUTO, solver_options=None):
        H = self.horizon = int(horizon)
        self.u_min, self.u_max, self.terminal = float(u_min), float(u_max), terminal
        self.sqp_iterations, self.solver_name = int(sqp_iterations), qp_path(solver, H)
        self.model, self.steps = model, len(u_nom)
        K = np.asarray(gains, dtype=float).reshape(-1, NX)
        K_ext = np.concatenate([K, np.broadcast_to(np.asarray(gain_end, dtype=float).reshape(NX), (H, NX))])
        self.x_ext, self.u_ext = extended_nominal(model, x_nom, u_nom, u_pad, H)
        self._ref = ref_layout(H)
        self.refs = reference_rows(self.x_ext, self.u_ext, np.asarray(terminal_weights, dtype=float), K_ext, H)
        Q = np.asarray(Q, dtype=float)
        self.weights = WEIGHTS.pack(Q=Q, R=float(R), u_min=self.u_min, u_max=self.u_max)
        self._W_gn = np.tile(STAGE.weights.pack(Q=Q, R=float(R)), (1, H))  # Gauss-Newton's Hessians, (1, 21 H)
        self.nx, self.nz = NX * (H + 1), NX * (H + 1) + H
        self._sign = np.concatenate([np.ones(H), -np.ones(H)])
        self._dx1 = {}  # n -> the embedded errors' buffer (n, 5, 1) of a batch of n loops
        self._build(solver_options)
        self.reset()

    def _build(self, solver_options):
        """The compiled kernels on their buffers (one loop), the batch kernels, the QP's path."""
        H = self.horizon
        fns = compiled_kernels(self.model, H)
        self._prep, self._exact = Buffered(fns.prepare), Buffered(fns.prepare_exact)
        self._roll, self._lam = Buffered(fns.rollout), Buffered(fns.costates)
        for k in (self._prep, self._exact):
            k.input("w")[:] = self.weights
        # their inputs and outputs by name, asked of CasADi once (a step is a few microseconds)
        self._prep_in, self._exact_in = (self._prep.input("Z"), self._prep.input("ref")), tuple(
            self._exact.input(k) for k in ("Z", "ref", "lam"))
        self._prep_out, self._exact_out = dict(self._outputs(self._prep), W=self._W_gn), self._outputs(self._exact)
        self._lam_in = {name: self._lam.input(name) for name in QP_DATA + ("dX", "dU")}
        self._lam_out = self._lam.output("lam")
        self._batch = [Sweep(kernels(self.model, H).prepare, constant=(1, 2), chunks=(c,)) for c in BATCH_CHUNKS]
        for sweep in self._batch:
            sweep.set_constant(2, self.weights)
        if self.solver_name == RICCATI:
            self._qp, self._qp_data = BoxLQR(BoxPass(NX, H)), QP_DATA
            names = QP_DATA + ("lo", "hi", "x0")
        else:
            opts = dict(QP_OPTIONS[self.solver_name], error_on_fail=False)
            opts.update(QP_ACCURACY.get(self.solver_name, {}))
            opts.update(solver_options or {})
            self.solver = ca.conic("nmpc_qp", self.solver_name, {"h": ca.Sparsity.dense(H, H),
                                                                 "a": ca.Sparsity(0, H)}, opts)
            self._qp = Buffered(qp_path_function(compiled_condense(H), fns.rollout, self.solver, H))
            self._qp_data, names = ("lin", "W", "V_end"), ("lin", "W", "V_end", "lo", "hi", "dU_free", "dx0")
        self._qp_in = {name: self._qp.input(name) for name in names}  # asked of CasADi once
        # one loop's preparations as rows: the QP and the costates read their buffers in place, a batch's are copied
        self._prep_rows, self._exact_rows = ({k: a[0] for k, a in out.items()} for out in (self._prep_out,
                                                                                          self._exact_out))
        in_place = (self._prep_rows, self._exact_rows)
        self._feed_qp = Feed(self._qp.bind_input, self._qp_in, self._qp_data, in_place)
        self._feed_lam = Feed(self._lam.bind_input, self._lam_in, QP_DATA, in_place)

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
        self._next = None  # the step that continues the current loops
        self._state = None  # the loops' (Zbar, dZ, multipliers or None, last active sets or None) after their last step

    def keep(self, mask):
        """Keep only the loops ``mask`` of a batch (``loop.simulate`` drops the diverged ones)."""
        if self._state is not None:
            self._state = tuple(None if a is None else a[mask] for a in self._state)

    def reference(self, t):
        """The window problem of step ``t``: ``(x_ref (H+1, 4), u_ref (H,), P (4, 4))``."""
        ref = self._ref.view(self.refs[t])
        return ref["Xr"], ref["Ur"], ref["P"]

    def _cold_row(self, t):
        """The reference row of step ``t`` that linearizes at ``Z`` itself (a loop's first step)."""
        ref = self.refs[t].copy()
        ref[self._ref.slices["flag"]] = 0.0
        return ref

    # ---- the kernels on one loop or a batch --------------------------------------------------------

    @staticmethod
    def _outputs(kernel):
        """A kernel's output buffers by name, as one loop's rows ``(1, k)``."""
        fn = kernel.fn
        out = {fn.name_out(i): kernel.outputs[i][None] for i in range(fn.n_out())}
        out["M"] = out["M"].reshape(1, -1, NX + 1)
        return out

    def _prepare(self, Z, ref, lam=None):
        """The preparation of every row of ``Z (n, nz)`` with the reference row ``ref``: its outputs by name,
        one row per loop (Gauss-Newton, or with ``lam (4 H)`` the exact Hessian of one loop: ``None`` where that
        QP would not be convex). One loop runs on the single-loop buffers; a batch in the compiled kernels of
        fixed lengths (``BATCH_CHUNKS``): whole blocks of 64 loops, then the rest by 8, or by one more block of
        64 when that pads at most ``BATCH_PAD`` loops."""
        if lam is not None:
            inputs, out = self._exact_in, self._exact_out
            inputs[0][:], inputs[1][:], inputs[2][:] = Z[0], ref, lam
            self._exact.evaluate()
            return out if out["huu"][0, 0] > HUU_FLOOR else None
        if Z.shape[0] == 1:
            self._prep_in[0][:], self._prep_in[1][:] = Z[0], ref
            self._prep.evaluate()
            return self._prep_out
        n, big = Z.shape[0], BATCH_CHUNKS[0]
        split = n - n % big if n % big <= big - BATCH_PAD else n
        parts = []
        for sweep, rows in zip(self._batch, (slice(0, split), slice(split, n))):
            if rows.stop > rows.start:
                sweep.set_constant(1, ref)
                parts.append(sweep(Z[rows]))
        arrays = parts[0] if len(parts) == 1 else [np.concatenate([p[k] for p in parts]) for k in range(len(parts[0]))]
        out = dict(zip(self._prep_out, arrays), W=np.broadcast_to(self._W_gn, (n, self._W_gn.size)))
        out["M"] = out["M"].reshape(n, -1, NX + 1)
        return out

    def _feedback(self, prep, dx, s, previous=None):
        """Embed the measured errors ``dx (n, 4)`` in the prepared windows and solve their QPs with the shifts
        ``s (n,)`` (``None``: none), from the active sets ``previous (n, 2, H)`` (or ``None``) as well: ``(dZ (n, nz
        + H), qp (n,) bool, status (n,), active)``, ``active (n, 2, H)`` the QPs' active sets (``None`` when no QP
        ran). The QP runs for the loops whose window leaves a bound (or is not finite)."""
        n = dx.shape[0]
        dx1 = self._dx1.get(n)
        if dx1 is None:
            dx1 = self._dx1[n] = np.ones((n, NX + 1, 1))  # [dx0; 1] per loop, as matmul's column
        np.subtract(dx, prep["e0"], out=dx1[:, :NX, 0])
        dZ = np.matmul(prep["M"], dx1)[:, :, 0]
        v = dZ[:, self.nx :]
        outside = ~((v if s is None else v - s[:, None] * self._sign) <= prep["b"]).all(axis=1)
        status, active = np.zeros(n, dtype=int), None
        for i in outside.nonzero()[0]:
            active = np.zeros((n, 2, self.horizon)) if active is None else active
            rows = self._rows(prep, i)
            status[i] = self._solve_qp(rows, dZ[i], dx1[i, :NX, 0],
                                       0.0 if s is None else s[i], None if previous is None else previous[i],
                                       active[i])
        return dZ, outside, status, active

    def _solve_qp(self, prep, dz, dx0, s, previous, active):
        """The QP of one loop's window (``prep``: its preparation's rows) for the embedded ``dx0`` and the shift
        ``s``, checked by its optimality residual; writes its solution into ``dz[:nz]`` (the states by the
        linearized dynamics), its active set into ``active (2, H)`` (the Riccati passes, which start from
        ``previous`` as well) and returns the status. On a failure ``dz`` holds the unconstrained move clipped
        to the bounds, and a fallback is counted."""
        H, nx, qp, inputs = self.horizon, self.nx, self._qp, self._qp_in
        lo, hi = inputs["lo"], inputs["hi"]
        np.add(prep["lo"], s, out=lo)
        np.add(prep["hi"], s, out=hi)
        free = dz[nx : nx + H]
        self._feed_qp(prep)
        if self.solver_name == RICCATI:
            inputs["x0"][:] = dx0
            sol = qp.solve_from(free, previous)
            solved, kkt, dX, dU = sol.converged, sol.kkt, sol.x, sol.u
            active[0], active[1] = sol.active_lo, sol.active_hi
        else:
            inputs["dU_free"][:], inputs["dx0"][:] = free, dx0
            qp.evaluate()
            solved, kkt, dX, dU = True, qp.output("kkt")[0], qp.output("dX"), qp.output("dU")
        if solved and kkt <= KKT_TOL:
            dz[:nx], dz[nx : nx + H] = dX, dU
            return STATUS_OK
        self.fallbacks += 1
        roll = self._roll
        roll.input("lin")[:], roll.input("dx0")[:] = prep["lin"], dx0
        np.clip(free, lo, hi, out=roll.input("dU"))
        roll.evaluate()
        dz[:nx], dz[nx : nx + H] = roll.output("dX"), roll.input("dU")
        return STATUS_INVALID if solved and np.isfinite(kkt) else STATUS_SOLVER

    def _rows(self, prep, i=0):
        """Loop ``i``'s rows of the preparation ``prep`` (one loop's: its fixed rows, which kernels bind in place)."""
        if prep is self._prep_out:
            return self._prep_rows
        if prep is self._exact_out:
            return self._exact_rows
        return {k: a[i] for k, a in prep.items()}

    def _costates(self, prep, dz):
        """The multipliers of the dynamics ``lam_1 .. lam_H`` ``(4 H)`` at the QP's solution ``dz`` of ``prep``."""
        inputs = self._lam_in
        self._feed_lam(self._rows(prep))
        inputs["dX"][:], inputs["dU"][:] = dz[: self.nx], dz[self.nx : self.nz]
        self._lam.evaluate()
        return self._lam_out

    # ---- the steps ------------------------------------------------------------------------------

    def __call__(self, t, dx, shift=None):
        """The applied torque at step ``t`` for the (estimated) error ``dx`` (``(4,)`` or ``(n, 4)``) and
        the status (0: solved). ``shift`` is the input disturbance estimate: the model's torque is the
        commanded one plus ``shift``, and the bounds hold the commanded one. A call at a step that does not
        continue the previous call starts new loops from the nominal's window."""
        dx = np.asarray(dx, dtype=float)
        one = dx.ndim == 1
        dx = dx[None] if one else dx
        s = None if shift is None else np.broadcast_to(np.asarray(shift, dtype=float), (dx.shape[0],))
        u, status = (self._sqp if self.sqp_iterations > 1 else self._rti)(t, dx, s)
        return (min(max(float(u[0]), self.u_min), self.u_max), int(status[0])) if one else (
            np.clip(u, self.u_min, self.u_max), status)

    def _continues(self, t, n):
        return self._next == t and self._state is not None and len(self._state[0]) == n

    def _rti(self, t, dx, s):
        """One real-time iteration of every loop: the preparation of all, then their feedback."""
        clock = time.perf_counter
        c0 = clock()
        n, nz = dx.shape[0], self.nz
        previous = None
        if self._continues(t, n):  # the previous solutions, shifted in the kernel
            zbar, dZ, _, active = self._state
            ref, Z, previous = self.refs[t], zbar + dZ, shifted_active(active)
        else:
            ref = self._cold_row(t)
            Z = np.broadcast_to(ref[:nz], (n, nz))
        prep = self._prepare(Z, ref)
        c1 = clock()
        dZ, qp, status, active = self._feedback(prep, dx, s, previous)
        zbar = prep["Zbar"].copy()
        self._state, self._next = (zbar, dZ[:, :nz], None, active), t + 1
        self.iterations[t] = 1
        n_qp = int(np.count_nonzero(qp))
        self.steps_qp += n_qp
        self.steps_unconstrained += n - n_qp
        if n_qp:
            self.paths[t] = PATH_QP
        u = zbar[:, self.nx] + dZ[:, self.nx]
        self.feedback_time_s[t], self.prep_time_s[t] = clock() - c1, c1 - c0
        return u if s is None else u - s, status

    def _sqp(self, t, dx, s):
        """One SQP step of every loop in turn (``_sqp_step``), each from its previous solution and multipliers."""
        n, nz, nx = dx.shape[0], self.nz, self.nx
        c0 = time.perf_counter()
        previous = None
        if self._continues(t, n):
            zbar, dZ, lam, active = self._state
            Z, previous = zbar + dZ, shifted_active(active)
        else:
            Z, lam = np.broadcast_to(self.refs[t, :nz], (n, nz)), [None] * n
        zbar, dZ, lam_next = np.empty((n, nz)), np.empty((n, nz)), np.empty((n, NX * self.horizon))
        u, status, prep_s, iterations = np.empty(n), np.zeros(n, dtype=int), 0.0, 1
        active = np.zeros((n, 2, self.horizon))
        cold = self._cold_row(t)  # the reference row without the shift, the same for every loop
        for i in range(n):
            step = self._sqp_step(t, dx[i : i + 1], None if s is None else s[i : i + 1], Z[i : i + 1], lam[i],
                                  None if previous is None else previous[i : i + 1], cold)
            zbar[i], dZ[i], lam_next[i], status[i] = step.prep["Zbar"][0], step.dz[:nz], step.lam_next, step.status
            if step.active is not None:
                active[i] = step.active[0]
            u[i], prep_s = zbar[i, nx] + dZ[i, nx] - (0.0 if s is None else s[i]), prep_s + step.prep_s
            iterations = max(iterations, step.iterations)
            self.windows_converged += int(np.abs(dZ[i]).max() <= SQP_TOL)
            if step.path == PATH_QP:
                self.steps_qp += 1
                self.paths[t] = PATH_QP
            else:
                self.steps_unconstrained += 1
        self.iterations[t] = iterations
        self._state, self._next = (zbar, dZ, lam_next, active), t + 1
        self.feedback_time_s[t], self.prep_time_s[t] = time.perf_counter() - c0 - prep_s, prep_s
        return u, status

    def _prepared(self, Z, ref, lam):
        """``_prepare`` with the exact Hessian and ``lam``, or Gauss-Newton where that QP would not be convex."""
        prep = self._prepare(Z, ref, lam)
        return self._prepare(Z, ref) if prep is None else prep

    def _sqp_step(self, t, dx, s, Z, lam, previous, cold):
        """One loop's SQP step from its previous solution ``Z (1, nz)`` (to be shifted), the multipliers ``lam (4
        H)`` of its last QP, shifted, and its active set ``previous (1, 2, H)`` (or ``None``), shifted; ``lam =
        None`` starts a loop at ``Z``, the nominal's window. The first QP uses the exact Hessian too (Gauss-Newton
        at a start, or where it would not be convex); the iterations follow (``_iterate``). ``cold``: the
        reference row of step ``t`` without the shift (``_cold_row``). Returns ``_Solved``."""
        c0 = time.perf_counter()
        prep = self._prepare(Z, cold) if lam is None else self._prepared(Z, self.refs[t], lam)
        prep_s = time.perf_counter() - c0
        dZ, qp, status, active = self._feedback(prep, dx, s, previous)
        first = _Solved(prep, dZ[0], PATH_QP if qp[0] else PATH_UNCONSTRAINED, int(status[0]), 1, None, prep_s,
                        active)
        done = self._iterate(dx, s, cold, first)
        lam = self._costates(done.prep, done.dz).reshape(self.horizon, NX)
        return done._replace(prep={"Zbar": done.prep["Zbar"].copy()},
                             lam_next=np.concatenate([lam[1:], lam[-1:]]).ravel())

    def _iterate(self, dx, s, ref, step):
        """The SQP iterations after the first at one step (``step``: the first, a ``_Solved``). Each iteration
        prepares the window at the new iterate (``ref``: no shift) with the exact Hessian and the last QP's
        multipliers (Gauss-Newton where that QP would not be convex), and solves its QP from the last QP's active
        set, until the applied torque moves by at most ``SQP_TOL``."""
        nz = self.nz
        while step.iterations < self.sqp_iterations and abs(step.dz[self.nx]) > SQP_TOL:
            Z = (step.prep["Zbar"][0] + step.dz[:nz])[None]
            lam = self._costates(step.prep, step.dz)
            prep = self._prepared(Z, ref, lam)
            dZ, qp, st, active = self._feedback(prep, dx, s, step.active)
            step = step._replace(prep=prep, dz=dZ[0], path=max(step.path, int(qp[0])),
                                 status=max(step.status, int(st[0])), iterations=step.iterations + 1,
                                 active=step.active if active is None else active)
        return step

    # ---- one window, for inspection and the tests -------------------------------------------------

    def prepare_window(self, t, x_bar=None, u_bar=None, lam=None):
        """Prepare the window of step ``t`` at ``x_bar (H+1, 4)``, ``u_bar (H,)`` (default: the nominal's window),
        without the shift; with ``lam (H, 4)`` with the exact Hessian of the Lagrangian. For inspection and the
        tests: the next call of the controller starts a new loop. Returns ``WindowQP``."""
        H, ref = self.horizon, self._cold_row(t)
        z = ref[: self.nz] if x_bar is None else np.concatenate([np.ravel(x_bar), u_bar])
        prep = self._prepare(z[None], ref, None if lam is None else np.ravel(lam))
        if prep is None:
            raise NumericalError("not_convex", f"the window of step {t} with these multipliers has a stage Hessian "
                                 f"R + B' P B below {HUU_FLOOR:g}: its exact QP is not convex")
        self._window, self._next = (prep, ref), None
        lin, r = STAGE.lin.view(prep["lin"][0].reshape(H, -1)), self._ref.view(ref)
        x_bar, u_bar = prep["Zbar"][0, : self.nx].reshape(H + 1, NX), prep["Zbar"][0, self.nx :]
        return WindowQP(t, x_bar.copy(), u_bar.copy(), lin["A"].copy(), lin["B"].copy(), lin["c"].copy(),
                        prep["W"][0].reshape(H, -1).copy(), r["Xr"].copy(), r["Ur"].copy(), r["P"].copy())

    def solve_window(self, dx, shift=0.0):
        """The QP of the window prepared last for the measured error ``dx (4,)`` (relative to the nominal) and
        ``shift``: the fast path or the QP, as in a step. Returns ``WindowMove``."""
        prep = self._window[0]
        dZ, qp, status, _ = self._feedback(prep, np.atleast_2d(dx), np.atleast_1d(float(shift)))
        H, nx, dz = self.horizon, self.nx, dZ[0]
        lam = self._costates(prep, dz)
        return WindowMove(dz[:nx].reshape(H + 1, NX).copy(), dz[nx : self.nz].copy(), lam.reshape(H, NX).copy(),
                          PATH_QP if qp[0] else PATH_UNCONSTRAINED, int(status[0]))

