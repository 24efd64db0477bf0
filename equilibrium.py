"""Equilibria of the flexible link (docs/model.md, "Equilibria").

At rest (``qd = 0``) the equations of motion reduce to the static equations
``G(q) = [u, 0]``. Two ways to solve them:

- ``static_equilibrium(u, q0)``: Newton root finding on ``G(q) - [u, 0] = 0``
  in ``q`` for a given torque; from ``th1 = 45 deg`` with ``u = 0`` it reaches
  the hanging rest ``x_eq1 = 0``.
- ``equilibrium_at(theta1)``: ``th1`` prescribed; ``th2`` solves ``G2 = 0``
  (Newton), and the torque is ``u = G1``. At ``th1 = 90 deg`` the root is
  ``th2 = -90 deg`` and ``u = g (m1 lc1 + m2 l1)``.
"""

import functools
import math
import pathlib
from typing import NamedTuple

import numpy as np

from dynamics import PARAMETER_SETS, check_params, derivation_key, symbolic_model
from flexlink.base import generated
from flexlink.base.errors import InputError, NumericalError

TOL = 1e-12  # residual tolerance of the root finding [N m]
MAX_ITER = 50
Q_START = (math.radians(45.0), 0.0)  # the report's start of the search for x_eq1 [rad]


class RootResult(NamedTuple):
    """Outcome of a Newton root finding on the static equations."""

    q: np.ndarray  # (2,) joint angles [rad]
    u: float  # torque [N m]
    iterations: int
    residual: float  # |G(q) - [u, 0]| at the end [N m]
    history: np.ndarray  # (iterations + 1, 2) iterates of q [rad]


def _lambdify_static(name, params):
    import sympy as sp

    sym = symbolic_model()
    values = dict(zip(sym.p, params.as_array()))
    return sp.lambdify(list(sym.x[:2]), getattr(sym, name).subs(values), "numpy")


@functools.lru_cache(maxsize=32)
def _static_functions(params):
    """Numeric ``G(q)`` and ``dG/dq`` generated from the SymPy derivation (the parameters substituted),
    cached as generated code (``flexlink.base.generated``): a warm start needs no SymPy."""
    key = derivation_key() + [pathlib.Path(__file__).read_text(), repr(params.as_array().tolist())]
    G, dG = (generated.cached(key + [name], lambda name=name: _lambdify_static(name, params), vars(np))
             for name in ("G", "dG"))
    return (lambda qv: np.asarray(G(*qv), dtype=float).reshape(2)), (lambda qv: np.asarray(dG(*qv), dtype=float))


def static_equilibrium(u=0.0, q0=Q_START, params=PARAMETER_SETS[1], tol=TOL, max_iter=MAX_ITER):
    """Newton root finding on ``G(q) = [u, 0]`` from ``q0``.

    Returns a ``RootResult``. Raises ``InputError`` for a non-finite start or
    torque, and ``NumericalError`` (status ``not_converged`` or ``singular``)
    when the iteration does not reach ``tol`` within ``max_iter`` steps or the
    Jacobian is singular.
    """
    G, dG = _static_functions(check_params(params))
    q = np.array(q0, dtype=float)
    if q.shape != (2,) or not np.all(np.isfinite(q)):
        raise InputError(f"q0 must be two finite angles, got {q0!r}")
    if not math.isfinite(u):
        raise InputError(f"u must be finite, got {u!r}")
    target = np.array([u, 0.0])
    history = [q.copy()]
    residual = np.linalg.norm(G(q) - target)
    for it in range(1, max_iter + 1):
        J = dG(q)
        if abs(np.linalg.det(J)) < 1e-14:
            raise NumericalError(
                "singular", f"static equilibrium: singular Jacobian at q = {q} after {it - 1} iterations"
            )
        q = q - np.linalg.solve(J, G(q) - target)
        history.append(q.copy())
        residual = np.linalg.norm(G(q) - target)
        if residual <= tol:
            return RootResult(q, float(u), it, float(residual), np.array(history))
    raise NumericalError(
        "not_converged",
        f"static equilibrium: Newton did not converge in {max_iter} iterations (residual {residual:.3e})",
    )


def equilibrium_at(theta1, params=PARAMETER_SETS[1], theta2_guess=None, theta2=None, tol=TOL, max_iter=MAX_ITER):
    """The equilibrium with the prescribed link-1 angle ``theta1`` [rad].

    ``th2`` solves ``G2(theta1, th2) = 0`` by Newton from ``theta2_guess``
    (default ``-theta1``), and ``u = G1(theta1, th2)``. When ``theta2`` is
    given, it is checked instead of solved for: a pair that is no equilibrium
    raises ``InputError``. Returns ``(x_eq (4,), u_eq)``.

    Raises ``NumericalError`` (status ``not_converged``, ``singular`` or
    ``diverged``) when Newton does not reach ``tol``.
    """
    G, dG = _static_functions(check_params(params))
    if not math.isfinite(theta1):
        raise InputError(f"theta1 must be finite, got {theta1!r}")
    if theta2 is not None:
        residual = abs(G((theta1, theta2))[1])
        if residual > 1e-9:
            raise InputError(
                f"(theta1, theta2) = ({theta1!r}, {theta2!r}) is no equilibrium: G2 = {residual:.3e} N m"
            )
        th2 = float(theta2)
    else:
        th2 = -theta1 if theta2_guess is None else float(theta2_guess)
        residual = abs(G((theta1, th2))[1])
        it = 0
        while residual > tol:
            if it == max_iter:
                raise NumericalError(
                    "not_converged",
                    f"equilibrium_at(theta1={theta1!r}): Newton on G2 did not converge in {max_iter} "
                    f"iterations (residual {residual:.3e} N m)"
                )
            slope = dG((theta1, th2))[1, 1]
            if abs(slope) < 1e-14:
                raise NumericalError(
                    "singular", f"equilibrium_at(theta1={theta1!r}): dG2/dth2 vanishes at th2 = {th2!r}"
                )
            th2 -= G((theta1, th2))[1] / slope
            residual = abs(G((theta1, th2))[1])
            it += 1
            if not math.isfinite(residual):
                raise NumericalError("diverged", f"equilibrium_at(theta1={theta1!r}): Newton diverged")
    u = G((theta1, th2))[0]
    return np.array([theta1, th2, 0.0, 0.0]), float(u)


def equilibria(params=PARAMETER_SETS[1]):
    """The two equilibria of the task: ``((x_eq1, u_eq1), (x_eq2, u_eq2))``.

    ``x_eq1``: Newton on the static equations with ``u = 0`` from ``th1 = 45
    deg``. ``x_eq2``: ``th1 = 90 deg``, ``th2`` from ``G2 = 0``, ``u`` from
    ``G1``. States are ``(4,)``, torques in N m. Computed once per parameter set; the
    arrays returned are the caller's own.
    """
    (x_eq1, u_eq1), (x_eq2, u_eq2) = _equilibria(check_params(params))
    return (x_eq1.copy(), u_eq1), (x_eq2.copy(), u_eq2)


@functools.lru_cache(maxsize=32)
def _equilibria(params):
    root = static_equilibrium(0.0, Q_START, params)
    x_eq1 = np.array([root.q[0], root.q[1], 0.0, 0.0])
    x_eq2, u_eq2 = equilibrium_at(math.radians(90.0), params)
    return (x_eq1, 0.0), (x_eq2, u_eq2)
