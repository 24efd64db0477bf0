"""The trajectory that Tasks 3 to 5 track, and its linearization (docs/model.md, "TV-LQR tracking").

``Nominal`` is plain data: Task 2's optimum ``(x_opt, u_opt)`` and the model
it was computed on. ``linearize`` gives the Jacobians of the step along it
and at the final equilibrium, which pads every window that runs past its end.
"""

import dataclasses
from typing import NamedTuple

import numpy as np

import dynamics
from equilibrium import equilibria
from ltv_solver_LQR import solve_lqr


@dataclasses.dataclass(frozen=True)
class Nominal:
    """Task 2's optimum: ``t (N,)``, ``x (N, 4)``, ``u (N-1,)`` on the model ``(params, dt, method)``.

    ``fingerprint`` identifies the result it came from (``results_io.content_fingerprint``).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    params: dynamics.Params
    dt: float
    method: str = "euler"
    fingerprint: str = ""

    @property
    def steps(self):
        """Number of steps ``N - 1``."""
        return self.u.shape[0]

    @property
    def model(self):
        return dynamics.model(self.params, self.dt, self.method)

    def head(self, steps):
        """The first ``steps`` steps of this nominal."""
        return dataclasses.replace(self, t=self.t[: steps + 1], x=self.x[: steps + 1], u=self.u[:steps])


class Linearization(NamedTuple):
    """Jacobians of the step along a nominal, and the final equilibrium that pads windows past its end."""

    A: np.ndarray  # (N-1, 4, 4)
    B: np.ndarray  # (N-1, 4, 1)
    A_end: np.ndarray  # (4, 4) at the final equilibrium (x_eq2, u_eq2)
    B_end: np.ndarray  # (4, 1)
    u_end: float  # u_eq2 [N m]


def linearize(nominal):
    """The ``Linearization`` of ``nominal``."""
    A, B = dynamics.jacobians(nominal.x[:-1], nominal.u, nominal.params, nominal.dt, nominal.method)
    _, (x_eq2, u_eq2) = equilibria(nominal.params)
    A_end, B_end = dynamics.jacobians(x_eq2, u_eq2, nominal.params, nominal.dt, nominal.method)
    return Linearization(A, B, A_end, B_end, u_eq2)


def tvlqr(lin, Q, R, QT):
    """The TV-LQR ``LQRSolution`` along ``lin`` (Riccati backward from ``P_{N-1} = QT``)."""
    return solve_lqr(lin.A, lin.B, Q, R, QT)


def bounds_warning(nominal, u_min, u_max, u_end=None):
    """One line when the bounds cannot hold the nominal torque somewhere, else ``None``.

    Names the first step where ``u_opt`` (or, past the end, the final equilibrium's ``u_end``)
    lies outside ``[u_min, u_max]``, and the torque needed there.
    """
    u = nominal.u if u_end is None else np.append(nominal.u, u_end)
    outside = np.flatnonzero((u < u_min) | (u > u_max))
    if len(outside) == 0:
        return None
    k = int(outside[0])
    where = f"step {k} ({k * nominal.dt:.2f} s)" if k < nominal.steps else "the final equilibrium"
    return (f"warning: the nominal torque leaves [{u_min:g}, {u_max:g}] N m at {where}: {u[k]:.4g} N m, "
            f"{len(outside)} steps")
