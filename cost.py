"""Quadratic tracking cost of the optimal control problem (docs/model.md, "The optimal control problem").

For ``x (N, 4)`` and ``u (N-1,)``::

    J = sum_{k=0}^{N-2} [ 1/2 |x_k - xr_k|_Q^2 + 1/2 R (u_k - ur_k)^2 ]
        + 1/2 |x_{N-1} - xr_{N-1}|_QT^2

The reference ``u_ref`` has ``N`` samples; its last one is not used.
"""

import dataclasses
from typing import NamedTuple

import numpy as np

from dynamics import NU, NX
from flexlink.base.errors import InputError

Q_TASK2, R_TASK2 = (100.0, 100.0, 1.0, 1.0), 1.0  # the report's weights of Tasks 1 and 2 (Task 3 keeps them)


class TrackingWeights(NamedTuple):
    """The default weights of one parameter set's trackers: diagonals of Q and R."""

    tvlqr: tuple  # (Q (4,), R) of Task 3's TV-LQR
    mpc: tuple  # (Q (4,), R) of Task 4's MPCs (and of the TV-LQR they are compared with)


HEAVY = ((1.0, 1e4, 5e3, 1.0), 0.1)  # Sets 2 and 3: chosen by the weight study (docs/model.md, "Tracking weights")
TRACKING_WEIGHTS = {  # per parameter set; a set without an entry takes Set 1's
    1: TrackingWeights((Q_TASK2, R_TASK2), ((200.0, 200.0, 1.0, 1.0), 0.1)),  # the report's
    2: TrackingWeights(HEAVY, HEAVY),
    3: TrackingWeights(HEAVY, HEAVY),
}


def tracking_weights(param_set, tracker):
    """``(Q (4,), R)`` by default of ``tracker`` (``"tvlqr"`` or ``"mpc"``) on the parameter set ``param_set``."""
    return getattr(TRACKING_WEIGHTS.get(param_set, TRACKING_WEIGHTS[1]), tracker)


class CostGradients(NamedTuple):
    """First derivatives of the stage and terminal costs."""

    q: np.ndarray  # (N-1, 4) d l_k / d x_k = Q (x_k - xr_k)
    r: np.ndarray  # (N-1, 1) d l_k / d u_k = R (u_k - ur_k)
    qT: np.ndarray  # (4,) d l_T / d x_{N-1} = QT (x_{N-1} - xr_{N-1})


def _weight(name, value, size):
    W = np.atleast_2d(np.asarray(value, dtype=float))
    if W.shape != (size, size):
        raise InputError(f"{name} must have shape ({size}, {size}), got {W.shape}")
    if not np.all(np.isfinite(W)):
        raise InputError(f"{name} must be finite")
    if not np.allclose(W, W.T, rtol=0, atol=1e-12 * max(1.0, np.abs(W).max())):
        raise InputError(f"{name} must be symmetric")
    return W


@dataclasses.dataclass(frozen=True)
class TrackingCost:
    """Quadratic tracking cost with weights ``Q (4, 4)``, ``R (1, 1)``, ``QT (4, 4)``.

    ``x_ref (N, 4)``, ``u_ref (N,)``. ``Q`` and ``QT`` must be positive
    semidefinite, ``R`` positive definite. Hessians are the constant weights:
    ``d2l/dx2 = Q``, ``d2l/du2 = R``, ``d2l_T/dx2 = QT``.
    """

    x_ref: np.ndarray
    u_ref: np.ndarray
    Q: np.ndarray = dataclasses.field(default_factory=lambda: np.diag(Q_TASK2))
    R: np.ndarray = dataclasses.field(default_factory=lambda: np.array([[R_TASK2]]))
    QT: np.ndarray = None

    def __post_init__(self):
        x_ref = np.asarray(self.x_ref, dtype=float)
        u_ref = np.asarray(self.u_ref, dtype=float).reshape(-1)
        if x_ref.ndim != 2 or x_ref.shape[1] != NX or x_ref.shape[0] < 2:
            raise InputError(f"x_ref must have shape (N, 4) with N >= 2, got {x_ref.shape}")
        if u_ref.shape != (x_ref.shape[0],):
            raise InputError(f"u_ref must have shape ({x_ref.shape[0]},), got {u_ref.shape}")
        if not (np.all(np.isfinite(x_ref)) and np.all(np.isfinite(u_ref))):
            raise InputError("x_ref and u_ref must be finite")
        Q = _weight("Q", self.Q, NX)
        R = _weight("R", self.R, NU)
        QT = Q.copy() if self.QT is None else _weight("QT", self.QT, NX)
        for name, W in (("Q", Q), ("QT", QT)):
            if np.linalg.eigvalsh(W).min() < -1e-12 * max(1.0, np.abs(W).max()):
                raise InputError(f"{name} must be positive semidefinite, got eigenvalues {np.linalg.eigvalsh(W)}")
        if R[0, 0] <= 0:
            raise InputError(f"R must be positive definite, got {float(R[0, 0])!r}")
        for name, value in (("x_ref", x_ref), ("u_ref", u_ref), ("Q", Q), ("R", R), ("QT", QT)):
            object.__setattr__(self, name, value)

    @property
    def N(self):
        """Number of samples of the horizon."""
        return self.x_ref.shape[0]

    def check_trajectory(self, x, u):
        """Validate ``x (N, 4)`` and ``u (N-1,)``; returns them as float arrays."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float).reshape(-1)
        if x.shape != (self.N, NX):
            raise InputError(f"x must have shape ({self.N}, 4), got {x.shape}")
        if u.shape != (self.N - 1,):
            raise InputError(f"u must have shape ({self.N - 1},), got {u.shape}")
        return x, u

    def stage_costs(self, x, u):
        """Stage costs ``(N-1,)`` and terminal cost of the trajectory ``(x, u)``."""
        dx = x - self.x_ref
        du = u - self.u_ref[:-1]
        stage = 0.5 * np.einsum("ki,ij,kj->k", dx[:-1], self.Q, dx[:-1]) + 0.5 * self.R[0, 0] * du**2
        terminal = 0.5 * dx[-1] @ self.QT @ dx[-1]
        return stage, float(terminal)

    def total(self, x, u):
        """The cost ``J`` of ``x (N, 4)``, ``u (N-1,)``."""
        stage, terminal = self.stage_costs(x, u)
        return float(np.sum(stage) + terminal)

    def difference(self, x_new, u_new, x_old, u_old):
        """``J(x_new, u_new) - J(x_old, u_old)``, accurate when the two are close.

        Each quadratic term is differenced as ``1/2 (a - b)' W (a + b)``, so the
        result keeps its relative precision where subtracting two totals of
        order ``J`` would lose it to rounding (Armijo tests near the optimum).
        """
        ddx = x_new - x_old
        sdx = x_new + x_old - 2 * self.x_ref
        ddu = u_new - u_old
        sdu = u_new + u_old - 2 * self.u_ref[:-1]
        stage = 0.5 * np.einsum("ki,ij,kj->", ddx[:-1], self.Q, sdx[:-1]) + 0.5 * self.R[0, 0] * (ddu @ sdu)
        return float(stage + 0.5 * ddx[-1] @ self.QT @ sdx[-1])

    def gradients(self, x, u):
        """``CostGradients`` of the stage and terminal costs along ``(x, u)``."""
        dx = x - self.x_ref
        du = u - self.u_ref[:-1]
        return CostGradients(q=dx[:-1] @ self.Q, r=(du * self.R[0, 0])[:, None], qT=self.QT @ dx[-1])
