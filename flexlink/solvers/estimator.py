"""State estimation along the nominal: a time-varying Kalman filter on the error dynamics.

The plant is measured as ``y_t = C x_t + v_t`` with ``C = I`` (full state) or
``C = [I_2, 0]`` (the two angles, as encoders give them) and ``v_t`` white
Gaussian noise of covariance ``V``. The filter estimates the error
``e_t = x_t - x_opt_t`` and, optionally, a constant input disturbance ``d``
(the plant acts as if it received ``u + d``; a constant model error such as a
heavier arm looks like that at steady state). Its state is ``z = [e, d]``
with the model linearized along the nominal::

    z_{t+1} = [[A_t, B_t], [0, 1]] z_t + [B_t; 0] du_t + w_t,   y_t - C x_opt_t = [C, 0] z_t + v_t,

``w ~ N(0, W)``. The gains ``L_t`` depend only on the nominal, so they come
from one forward Riccati recursion before the loop, compiled like the
controller's (``fastcall.Sweep``)::

    S_t = C P_t C' + V,   L_t = P_t C' S_t^{-1},   P_t^+ = (I - L_t C) P_t (I - L_t C)' + L_t V L_t',
    P_{t+1} = A_t P_t^+ A_t' + W,

``P_t`` the covariance before the measurement of step ``t``. In the loop the
prediction uses the non-linear model (``x_opt + e`` stepped with the torque
the plant is believed to receive, ``u + d``), so that with no noise and no
model error the estimate is exact; the correction uses the precomputed gain:
``z <- z + L_t (y_t - C (x_opt_t + e))``.

Observability: with both angles measured, ``(A_t, C)`` is observable along the
nominal (the velocities follow from the angles through the dynamics). The
disturbance enters through ``B_t``; it is observable when the augmented pair
is, i.e. when no transmission zero of ``(A_t, B_t, C)`` sits at 1; for this
arm the torque moves the first angle directly, so a constant ``d`` shows as a
steady drift of ``th1`` and is observable (``observability_rank`` checks it).
"""

import functools
from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import NX
from flexlink.base.errors import InputError
from flexlink.base.fastcall import Sweep, flat, mat

MEASUREMENTS = ("full", "positions")  # what the controller sees: the state, or the two angles
KF_NOISE_FLOOR = 1e-6  # [rad] the smallest measurement sigma the filter assumes (run.sensing_of)
VARIANCE_FLOOR = 1e-18  # [rad^2] the filter never assumes a perfect sensor (S must be invertible)


def output_matrix(measure):
    """``C``: ``(4, 4)`` for ``"full"``, ``(2, 4)`` for ``"positions"``."""
    if measure not in MEASUREMENTS:
        raise InputError(f"measure must be one of {', '.join(MEASUREMENTS)}, got {measure!r}")
    return np.eye(NX) if measure == "full" else np.eye(NX)[:2]


class FilterGains(NamedTuple):
    """The time-varying Kalman gains and covariances along a nominal (``steps`` steps)."""

    L: np.ndarray  # (steps, nz, m) gains
    P_prior: np.ndarray  # (steps, nz, nz) covariance before each measurement
    P_post: np.ndarray  # (steps, nz, nz) after it
    C: np.ndarray  # (m, 4)
    disturbance: bool  # whether z includes the input disturbance d


def _augmented(A, B, disturbance):
    """``A_z (steps, nz, nz)`` of the error (and disturbance) dynamics."""
    steps = A.shape[0]
    if not disturbance:
        return A
    Az = np.zeros((steps, NX + 1, NX + 1))
    Az[:, :NX, :NX] = A
    Az[:, :NX, NX] = B[:, :, 0]
    Az[:, NX, NX] = 1.0
    return Az


@functools.lru_cache(maxsize=8)
def _filter_step(nz, m):
    """One step of the filter's Riccati recursion as a CasADi function (Joseph form)."""
    P = ca.SX.sym("P", nz * nz)
    A, C, W, V = ca.SX.sym("A", nz * nz), ca.SX.sym("C", m * nz), ca.SX.sym("W", nz * nz), ca.SX.sym("V", m * m)
    Pm, Am, Cm, Wm, Vm = mat(P, nz, nz), mat(A, nz, nz), mat(C, m, nz), mat(W, nz, nz), mat(V, m, m)
    S = Cm @ Pm @ Cm.T + Vm
    L = ca.solve(S, Cm @ Pm).T  # P C' S^-1, S and P symmetric
    IKC = ca.SX.eye(nz) - L @ Cm
    P_post = IKC @ Pm @ IKC.T + L @ Vm @ L.T
    P_next = Am @ P_post @ Am.T + Wm
    P_next = (P_next + P_next.T) / 2
    return ca.Function("kalman_step", [P, A, C, W, V], [flat(P_next), ca.vertcat(flat(L), flat(P_post))])


def kalman_gains(A, B, C, W, V, P0, disturbance=False):
    """The ``FilterGains`` along ``A (steps, 4, 4)``, ``B (steps, 4, 1)`` for the output matrix ``C (m, 4)``.

    ``W (nz, nz)`` and ``V (m, m)`` are the process and measurement noise
    covariances, ``P0 (nz, nz)`` the covariance of the initial estimate,
    ``nz = 5`` with the disturbance state, else 4.
    """
    steps = A.shape[0]
    Az = _augmented(np.asarray(A, dtype=float), np.asarray(B, dtype=float), disturbance)
    nz = Az.shape[1]
    C = np.asarray(C, dtype=float)
    m = C.shape[0]
    Cz = np.hstack([C, np.zeros((m, nz - NX))])
    W, V, P0 = (np.asarray(a, dtype=float) for a in (W, V, P0))
    for name, M, size in (("W", W, nz), ("V", V, m), ("P0", P0, nz)):
        if M.shape != (size, size) or not np.all(np.isfinite(M)):
            raise InputError(f"{name} must be a finite ({size}, {size}) matrix, got shape {M.shape}")
    V = V + VARIANCE_FLOOR * np.eye(m)
    sweep = Sweep(_filter_step(nz, m), accumulate=True, constant=(2, 3, 4))
    sweep.set_constant(2, Cz.ravel())
    sweep.set_constant(3, W.ravel())
    sweep.set_constant(4, V.ravel())
    P_next, out = sweep(P0.ravel(), Az.reshape(steps, -1))
    P_prior = np.concatenate([P0[None], P_next[:-1].reshape(steps - 1, nz, nz)]) if steps > 1 else P0[None]
    L = out[:, : nz * m].reshape(steps, nz, m)
    P_post = out[:, nz * m :].reshape(steps, nz, nz)
    return FilterGains(L, P_prior, P_post, C, disturbance)


def observability_rank(A, B, C, disturbance=True):
    """Rank of the observability matrix of the (augmented) pair at one step, ``A (4, 4)``, ``B (4, 1)``."""
    Az = _augmented(A[None], B[None], disturbance)[0]
    nz = Az.shape[0]
    Cz = np.hstack([C, np.zeros((C.shape[0], nz - NX))])
    obs = np.vstack([Cz @ np.linalg.matrix_power(Az, k) for k in range(nz)])
    return int(np.linalg.matrix_rank(obs, tol=1e-10 * np.abs(obs).max()))


class Estimator:
    """The filter running along the loop for a batch of ``n`` closed loops.

    ``model`` is the controller's model (it predicts with it), ``x_opt (N, 4)``
    the nominal, ``gains`` a ``FilterGains``. Call ``start(y0)`` once, then
    each step ``correct(t, y)`` (returns ``(e_hat (n, 4), d_hat (n,))``) and
    ``predict(t, u_cmd)``. The first estimate is taken from ``y0`` itself, so the
    correction of step 0 does not use ``y0`` a second time.
    """

    def __init__(self, model, x_opt, gains):
        self.x_opt, self.gains = x_opt, gains
        self._step = model.sweep("step")
        self.nz = gains.L.shape[1]

    def start(self, y0):
        """The initial estimate from the first measurement: measured states as measured, the rest 0."""
        y0 = np.atleast_2d(y0)
        n = y0.shape[0]
        self.z = np.zeros((n, self.nz))
        C = self.gains.C
        # the least-squares state of y0 = C (x_opt + e) with the unmeasured part at the nominal
        self.z[:, :NX] = (y0 - self.x_opt[0] @ C.T) @ np.linalg.pinv(C).T
        return self

    def correct(self, t, y):
        """Measurement update of step ``t``; returns ``(e_hat (n, 4), d_hat (n,))``."""
        if t > 0:  # step 0's measurement made the first estimate
            C = self.gains.C
            innovation = y - (self.x_opt[t] + self.z[:, :NX]) @ C.T
            self.z = self.z + innovation @ self.gains.L[t].T
        d = self.z[:, NX] if self.gains.disturbance else np.zeros(len(self.z))
        return self.z[:, :NX], d

    def predict(self, t, u_cmd):
        """Time update: step ``x_opt_t + e`` with ``u_cmd + d`` on the model."""
        u = np.atleast_1d(u_cmd) + (self.z[:, NX] if self.gains.disturbance else 0.0)
        x = self.x_opt[t] + self.z[:, :NX]
        (x_next,) = self._step(x, u)
        self.z[:, :NX] = x_next - self.x_opt[t + 1]

    def keep(self, rows):
        """Drop the loops that are no longer simulated (a diverged loop leaves the batch)."""
        self.z = self.z[rows]
