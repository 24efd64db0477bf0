"""Flexible link: the model, its discretization and its derivatives (Task 0).

Notation, used by every module of the project:

- ``x = [th1, th2, dth1, dth2]``, shape ``(4,)``: ``th1`` (rad) is the absolute
  angle of link 1 from the downward vertical, ``th2`` (rad) the angle of link 2
  relative to link 1, ``dth1``, ``dth2`` (rad/s) their rates.
- ``u = tau`` (N m), a scalar: the torque on joint 1. Joint 2 is passive.
- ``q = [th1, th2]``, ``qd = [dth1, dth2]``.
- Trajectories have rows in time: ``x`` is ``(N, 4)``, ``u`` is ``(N-1,)``
  and ``u[k]`` takes ``x[k]`` to ``x[k+1]``. Time is ``t[k] = k dt``.
- Jacobians of the discrete step ``x+ = f(x, u)``: ``A = df/dx`` ``(4, 4)``,
  ``B = df/du`` ``(4, 1)``; stacked along a trajectory ``(N-1, 4, 4)`` and
  ``(N-1, 4, 1)``. Gains ``K`` are ``(N-1, 1, 4)``.

The equations of motion are ``M(q) qdd + C(q, qd) qd + F qd + G(q) = [u, 0]``
(see ``docs/model.md``). SymPy derives ``M``, ``C``,
``G``, the continuous dynamics, the Forward Euler step and its Jacobians once
(``symbolic_model``). Every numeric function is generated from that single
derivation: CasADi functions for the solvers (``model``), compiled once per
parameter set, ``dt`` and method, and cached. The RK4 option composes the same
continuous dynamics; its derivatives, and the second derivatives of either
step, come from CasADi's automatic differentiation of that composition.
"""

import dataclasses
import functools
import math
import pathlib
from typing import TYPE_CHECKING, NamedTuple

import casadi as ca
import numpy as np

from flexlink.base import generated
from flexlink.base.errors import InputError
from flexlink.base.fastcall import Buffered, Sweep, flat

if TYPE_CHECKING:  # only for the annotations: SymPy is imported where the model is derived
    import sympy as sp

DT = 5e-3  # default sampling time [s]
NX = 4  # state dimension
NU = 1  # input dimension
METHODS = ("euler", "rk4")


@dataclasses.dataclass(frozen=True)
class Params:
    """Physical parameters of the arm. Order of ``as_array``: the field order."""

    m1: float  # mass of link 1 [kg]
    m2: float  # mass of link 2 [kg]
    l1: float  # length of link 1 [m]
    l2: float  # length of link 2 [m]
    lc1: float  # joint 1 to centre of mass of link 1 [m]
    lc2: float  # joint 2 to centre of mass of link 2 [m]
    I1: float  # inertia of link 1 about its centre of mass [kg m^2]
    I2: float  # inertia of link 2 about its centre of mass [kg m^2]
    f1: float  # viscous friction of joint 1 [N m s/rad]
    f2: float  # viscous friction of joint 2 [N m s/rad]
    k: float  # stiffness of the elastic joint [N m/rad]
    g: float = 9.81  # gravity [m/s^2]

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise InputError(f"Params.{field.name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise InputError(f"Params.{field.name} must be finite, got {value!r}")
            if field.name in ("f1", "f2", "k"):
                if value < 0:
                    raise InputError(f"Params.{field.name} must be non-negative, got {value!r}")
            elif value <= 0:
                raise InputError(f"Params.{field.name} must be positive, got {value!r}")
            object.__setattr__(self, field.name, float(value))

    def as_array(self):
        """The parameters as ``(12,)`` in the order m1 m2 l1 l2 lc1 lc2 I1 I2 f1 f2 k g."""
        return np.array(dataclasses.astuple(self))

    def scaled_masses(self, factor):
        """A copy with both masses and both inertias multiplied by ``factor``."""
        return dataclasses.replace(
            self, m1=self.m1 * factor, m2=self.m2 * factor, I1=self.I1 * factor, I2=self.I2 * factor
        )


def _symmetric_set(mass, length, lc, inertia, k):
    return Params(m1=mass, m2=mass, l1=length, l2=length, lc1=lc, lc2=lc, I1=inertia, I2=inertia, f1=1.0, f2=1.0, k=k)


PARAMETER_SETS = {
    1: _symmetric_set(1.0, 1.0, 0.5, 0.33, 0.5),
    2: _symmetric_set(2.0, 1.5, 0.75, 1.5, 0.6),
    3: _symmetric_set(1.5, 2.0, 1.0, 2.0, 0.7),
}
PARAM_NAMES = tuple(f.name for f in dataclasses.fields(Params))


# --------------------------------------------------------------------------
# Symbolic derivation (SymPy), done once per process.
# --------------------------------------------------------------------------


class SymbolicModel(NamedTuple):
    """SymPy expressions of the model, in the symbols ``x``, ``u``, ``p``, ``dt``."""

    x: "sp.Matrix"  # (4, 1) state symbols
    u: "sp.Symbol"  # input symbol
    p: tuple  # parameter symbols, in the order of PARAM_NAMES
    dt: "sp.Symbol"  # sampling time symbol
    M: "sp.Matrix"  # (2, 2) inertia matrix
    C: "sp.Matrix"  # (2, 2) Coriolis and centrifugal matrix
    G: "sp.Matrix"  # (2, 1) gravity and elastic torques
    F: "sp.Matrix"  # (2, 2) viscous friction
    f: "sp.Matrix"  # (4, 1) continuous dynamics dx/dt
    f_euler: "sp.Matrix"  # (4, 1) Forward Euler step x + dt f
    A_euler: "sp.Matrix"  # (4, 4) d f_euler / dx
    B_euler: "sp.Matrix"  # (4, 1) d f_euler / du
    dG: "sp.Matrix"  # (2, 2) dG/dq, for the equilibrium Newton iterations


@functools.lru_cache(maxsize=None)
def symbolic_model():
    """Derive M, C, G, F, f, the Euler step and its Jacobians with SymPy."""
    import sympy as sp  # here: a start with a warm cache needs no SymPy (see _lambdified)

    th1, th2, dth1, dth2, u = sp.symbols("th1 th2 dth1 dth2 u", real=True)
    p = sp.symbols(" ".join(PARAM_NAMES), positive=True)
    m1, m2, l1, l2, lc1, lc2, I1, I2, f1, f2, k, g = p
    dt = sp.Symbol("dt", positive=True)
    c2, s2 = sp.cos(th2), sp.sin(th2)

    M12 = I2 + lc2 * m2 * (l1 * c2 + lc2)
    M = sp.Matrix(
        [
            [I1 + I2 + lc1**2 * m1 + m2 * (l1**2 + 2 * l1 * lc2 * c2 + lc2**2), M12],
            [M12, I2 + lc2**2 * m2],
        ]
    )
    h = l1 * lc2 * m2 * s2
    C = sp.Matrix([[-h * dth2, -h * (dth1 + dth2)], [h * dth1, 0]])
    G = sp.Matrix(
        [
            g * lc1 * m1 * sp.sin(th1) + g * m2 * (l1 * sp.sin(th1) + lc2 * sp.sin(th1 + th2)),
            g * m2 * lc2 * sp.sin(th1 + th2) + 3 * k * s2 * c2**2,
        ]
    )
    F = sp.diag(f1, f2)

    q = sp.Matrix([th1, th2])
    qd = sp.Matrix([dth1, dth2])
    x = sp.Matrix([th1, th2, dth1, dth2])
    # M is 2x2: its adjugate over its determinant is the inverse in closed form.
    qdd = M.adjugate() * (sp.Matrix([u, 0]) - C * qd - F * qd - G) / M.det()
    f = sp.Matrix.vstack(qd, qdd)
    f_euler = x + dt * f
    return SymbolicModel(
        x=x,
        u=u,
        p=p,
        dt=dt,
        M=M,
        C=C,
        G=G,
        F=F,
        f=f,
        f_euler=f_euler,
        A_euler=f_euler.jacobian(x),
        B_euler=f_euler.jacobian(sp.Matrix([u])),
        dG=G.jacobian(q),
    )


def derivation_key():
    """What the generated code of the derivation depends on: this file (the derivation and how it is
    lambdified), the SymPy release and CasADi's version (for ``generated.cached``)."""
    import importlib.util

    spec = importlib.util.find_spec("sympy")
    release = pathlib.Path(spec.origin).with_name("release.py") if spec and spec.origin else None
    sympy = release.read_text() if release and release.exists() else "no sympy"
    return [pathlib.Path(__file__).read_text(), sympy, ca.__version__]


_CASADI_NAMESPACE = {**vars(math), "sin": ca.sin, "cos": ca.cos}  # what lambdify binds for the modules below


def _lambdify_casadi(name, with_dt):
    import sympy as sp

    sym = symbolic_model()
    args = [list(sym.x), sym.u, list(sym.p)] + ([sym.dt] if with_dt else [])
    return sp.lambdify(args, list(getattr(sym, name)), modules=[{"sin": ca.sin, "cos": ca.cos}, "math"], cse=True)


@functools.lru_cache(maxsize=None)
def _lambdified(name, with_dt):
    """The lambdified expression ``name`` of ``symbolic_model``, in ``x, u, p`` (and ``dt``): generated once,
    then from the cache of generated code (``flexlink.base.generated``), without SymPy."""
    return generated.cached(derivation_key() + [name, str(with_dt)], lambda: _lambdify_casadi(name, with_dt),
                            _CASADI_NAMESPACE)


def _sympy_to_casadi(name, params, x, u, dt=None):
    """Evaluate the SymPy expression ``name`` of ``symbolic_model`` on CasADi symbols, with numeric parameters.

    The result is the CasADi ``SX`` column of its entries in row-major order. The parameters enter as
    numbers, so CasADi folds them into the graph.
    """
    fn = _lambdified(name, dt is not None)
    values = [[x[i] for i in range(NX)], u, list(params.as_array())] + ([dt] if dt is not None else [])
    return ca.vertcat(*[ca.SX(e) for e in fn(*values)])


# --------------------------------------------------------------------------
# Compiled model (CasADi), cached per parameter set, dt and method.
# --------------------------------------------------------------------------


def check_dt(dt):
    """Return ``dt`` as a float, or raise ``InputError`` naming it."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating, np.integer)):
        raise InputError(f"dt must be a real number, got {dt!r}")
    if not math.isfinite(dt) or dt <= 0:
        raise InputError(f"dt must be positive and finite, got {dt!r}")
    return float(dt)


def check_params(params):
    """Return ``params`` if it is a ``Params``, else raise ``InputError``."""
    if not isinstance(params, Params):
        raise InputError(f"params must be a dynamics.Params, got {type(params).__name__}")
    return params


def check_method(method):
    """Return ``method`` if it is a known discretization, else raise ``InputError``."""
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    return method


class Model:
    """The discrete model for one parameter set, ``dt`` and method.

    Attributes are CasADi functions on column vectors (``x (4, 1)``, ``u``
    scalar), usable symbolically inside other CasADi graphs:

    - ``f_ct(x, u) -> xdot``: continuous dynamics;
    - ``step(x, u) -> x+``: the discrete step;
    - ``jac(x, u) -> (A_flat (16,), B (4,))``: Jacobians, ``A`` row-major;
    - ``hess(x, u, lam) -> H_flat (25,)``: Hessian of ``lam' step(x, u)`` in
      ``z = [x, u]``, row-major ``(5, 5)``.

    Use ``model(params, dt, method)`` to get the cached instance.
    """

    def __init__(self, params, dt, method):
        self.params, self.dt, self.method = params, dt, method
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u")
        lam = ca.SX.sym("lam", NX)
        xdot = _sympy_to_casadi("f", params, x, u)
        self.f_ct = ca.Function("f_ct", [x, u], [xdot], ["x", "u"], ["xdot"])
        if method == "euler":
            x_next = _sympy_to_casadi("f_euler", params, x, u, dt)
            A_flat = _sympy_to_casadi("A_euler", params, x, u, dt)
            B = _sympy_to_casadi("B_euler", params, x, u, dt)
        else:
            k1 = self.f_ct(x, u)
            k2 = self.f_ct(x + dt / 2 * k1, u)
            k3 = self.f_ct(x + dt / 2 * k2, u)
            k4 = self.f_ct(x + dt * k3, u)
            x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            A_flat = flat(ca.jacobian(x_next, x))
            B = ca.jacobian(x_next, u)
        z = ca.vertcat(x, u)
        H = ca.hessian(ca.dot(lam, x_next), z)[0]
        self.step = ca.Function("step", [x, u], [x_next], ["x", "u"], ["x_next"])
        self.jac = ca.Function("jacobians", [x, u], [ca.densify(A_flat), ca.densify(B)], ["x", "u"], ["A", "B"])
        self.hess = ca.Function("hessian", [x, u, lam], [ca.densify(flat(H))], ["x", "u", "lam"], ["H"])
        self._buffered = {}
        self._rollout = None
        self._batch = {}
        x_nom, K = ca.SX.sym("x_nom", NX), ca.SX.sym("K", NX)
        u_ff, w = ca.SX.sym("u_ff"), ca.SX.sym("w")
        u_cl = u_ff + ca.dot(K, x - x_nom)
        self.closed_loop_step = ca.Function(
            "closed_loop_step", [x, ca.vertcat(x_nom, u_ff, K, w)], [self.step(x, u_cl + w), u_cl]
        )

    def buffered(self, name):
        """The function ``name`` bound to buffers, for one sample. Built once and cached."""
        if name not in self._buffered:
            self._buffered[name] = Buffered(getattr(self, name))
        return self._buffered[name]

    def sweep(self, name, accumulate=False):
        """A new ``fastcall.Sweep`` of the function ``name`` along a batch or a trajectory (its own buffers)."""
        return Sweep(getattr(self, name), accumulate)

    def rollout(self, x0, x_nom, u_ff, K, w=None):
        """Closed-loop rollout without validation (see ``closed_loop_rollout``).

        ``x0 (4,)``, ``x_nom (steps, 4)``, ``u_ff (steps,)``, ``K (steps, 4)``, ``w (steps,)``.
        Returns ``x (steps+1, 4)`` and the controller's torques ``u (steps,)``.
        """
        steps = u_ff.shape[0]
        data = np.empty((steps, 2 * NX + 2))
        data[:, :NX] = x_nom[:steps]
        data[:, NX] = u_ff
        data[:, NX + 1 : 2 * NX + 1] = K.reshape(steps, NX)
        data[:, -1] = 0.0 if w is None else w
        if self._rollout is None:
            self._rollout = self.sweep("closed_loop_step", accumulate=True)
        xs, us = self._rollout(x0, data)
        x = np.empty((steps + 1, NX))
        x[0] = x0
        x[1:] = xs
        return x, us[:, 0]


@functools.lru_cache(maxsize=32)
def _cached_model(params, dt, method):
    return Model(params, dt, method)


def model(params=PARAMETER_SETS[1], dt=DT, method="euler"):
    """The compiled model for ``params``, ``dt`` and ``method``, built once and cached."""
    return _cached_model(check_params(params), check_dt(dt), check_method(method))


# --------------------------------------------------------------------------
# Public numeric interface.
# --------------------------------------------------------------------------


def _check_state_input(x, u):
    """Validate ``x (4,)`` with scalar ``u``, or ``x (n, 4)`` with ``u (n,)``."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.ndim not in (1, 2) or x.shape[-1] != NX:
        raise InputError(f"x must have shape (4,) or (n, 4), got {x.shape}")
    if x.ndim == 1 and u.size != 1:
        raise InputError(f"u must be a scalar for a single state, got shape {u.shape}")
    if x.ndim == 2 and u.shape not in ((x.shape[0],), (x.shape[0], 1)):
        raise InputError(f"u must have shape ({x.shape[0]},) for x of shape {x.shape}, got {u.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError("x must be finite, got NaN or Inf")
    if not np.all(np.isfinite(u)):
        raise InputError("u must be finite, got NaN or Inf")
    return x, u.reshape(-1)


def _evaluate(name, x, u, params, dt, method):
    x, u = _check_state_input(x, u)
    mdl = model(params, dt, method)
    if x.ndim == 1:
        return True, mdl.buffered(name)(x, u)
    if name not in mdl._batch:
        mdl._batch[name] = mdl.sweep(name)
    return False, mdl._batch[name](x, u)


def step(x, u, params=PARAMETER_SETS[1], dt=DT, method="euler"):
    """One discrete step ``x+ = f(x, u)``.

    ``x (4,)`` with scalar ``u`` gives ``(4,)``; ``x (n, 4)`` with ``u (n,)``
    gives ``(n, 4)``. ``method`` is ``"euler"`` (default) or ``"rk4"``.
    """
    single, (x_next,) = _evaluate("step", x, u, params, dt, method)
    return x_next if single else x_next.reshape(-1, NX)


def jacobians(x, u, params=PARAMETER_SETS[1], dt=DT, method="euler"):
    """Jacobians ``(A, B)`` of the discrete step at ``(x, u)``.

    Shapes ``(4, 4)``, ``(4, 1)`` for a single state, ``(n, 4, 4)``,
    ``(n, 4, 1)`` for a batch ``x (n, 4)``, ``u (n,)``.
    """
    single, (A, B) = _evaluate("jac", x, u, params, dt, method)
    if single:
        return A.reshape(NX, NX), B.reshape(NX, NU)
    return A.reshape(-1, NX, NX), B.reshape(-1, NX, NU)


def step_hessian(x, u, lam, params=PARAMETER_SETS[1], dt=DT, method="euler"):
    """Hessian ``(5, 5)`` of ``lam' f(x, u)`` in ``z = [x, u]`` for one sample."""
    lam = np.asarray(lam, dtype=float)
    if lam.shape != (NX,):
        raise InputError(f"lam must have shape (4,), got {lam.shape}")
    x, u = _check_state_input(x, u)
    if x.ndim != 1:
        raise InputError(f"x must have shape (4,), got {x.shape}")
    (H,) = model(params, dt, method).buffered("hess")(x, u, lam)
    return H.reshape(NX + NU, NX + NU)


def closed_loop_rollout(x0, x_nom, u_ff, K, params=PARAMETER_SETS[1], dt=DT, method="euler", disturbance=None):
    """Simulate the model under the time-varying affine feedback law

        u_t = u_ff_t + K_t (x_t - x_nom_t),   x_{t+1} = f(x_t, u_t + w_t),

    for ``t = 0 .. steps-1``, in one compiled loop. ``x0 (4,)``; ``x_nom (steps, 4)``
    or ``(steps+1, 4)`` (the last row is unused); ``u_ff (steps,)``; ``K (steps, 1, 4)``
    or ``(steps, 4)``; ``disturbance`` ``w (steps,)`` is a torque added by the plant
    (default none). Returns ``(x (steps+1, 4), u (steps,))``, ``u`` being the torque
    that the controller commands. ``K = 0`` gives the open-loop rollout of
    ``u_ff``. A rollout that blows up returns NaN or Inf rows; it is not an
    error here.
    """
    u_ff = np.asarray(u_ff, dtype=float).reshape(-1)
    steps = u_ff.shape[0]
    x0 = np.asarray(x0, dtype=float)
    x_nom = np.asarray(x_nom, dtype=float)
    K = np.asarray(K, dtype=float)
    if steps < 1:
        raise InputError("u_ff must hold at least one step")
    if x0.shape != (NX,) or not np.all(np.isfinite(x0)):
        raise InputError(f"x0 must be a finite array of shape (4,), got {x0.shape}")
    if x_nom.shape not in ((steps, NX), (steps + 1, NX)):
        raise InputError(f"x_nom must have shape ({steps}, 4) or ({steps + 1}, 4), got {x_nom.shape}")
    if K.shape not in ((steps, NU, NX), (steps, NX)):
        raise InputError(f"K must have shape ({steps}, 1, 4) or ({steps}, 4), got {K.shape}")
    w = None
    if disturbance is not None:
        w = np.asarray(disturbance, dtype=float).reshape(-1)
        if w.shape != (steps,):
            raise InputError(f"disturbance must have shape ({steps},), got {w.shape}")
    return model(params, dt, method).rollout(x0, x_nom, u_ff, K, w)


def continuous_dynamics(x, u, params=PARAMETER_SETS[1]):
    """Continuous dynamics ``dx/dt = f(x, u)``: ``(4,)`` or ``(n, 4)`` like ``x``."""
    single, (xdot,) = _evaluate("f_ct", x, u, params, DT, "euler")
    return xdot if single else xdot.reshape(-1, NX)


@functools.lru_cache(maxsize=32)
def _numpy_matrices(params):
    import sympy as sp

    sym = symbolic_model()
    values = dict(zip(sym.p, params.as_array()))
    args = list(sym.x)
    return {name: sp.lambdify(args, getattr(sym, name).subs(values), "numpy") for name in ("M", "C", "G")}


def _matrix(name, x, params):
    x = np.asarray(x, dtype=float)
    if x.shape != (NX,):
        raise InputError(f"x must have shape (4,), got {x.shape}")
    return np.asarray(_numpy_matrices(check_params(params))[name](*x), dtype=float)


def mass_matrix(x, params=PARAMETER_SETS[1]):
    """Inertia matrix ``M(q)`` ``(2, 2)`` at the state ``x (4,)`` (velocities unused)."""
    return _matrix("M", x, params)


def coriolis_matrix(x, params=PARAMETER_SETS[1]):
    """Coriolis and centrifugal matrix ``C(q, qd)`` ``(2, 2)`` at ``x (4,)``."""
    return _matrix("C", x, params)


def gravity_vector(x, params=PARAMETER_SETS[1]):
    """Gravity and elastic torques ``G(q)`` ``(2,)`` at ``x (4,)``."""
    return _matrix("G", x, params).reshape(2)


def forward_kinematics(x, params=PARAMETER_SETS[1]):
    """Positions of the elbow and the tip, ``(..., 2)`` each, for ``x (..., 4)``.

    ``p1 = l1 [sin th1, -cos th1]``, ``p2 = p1 + l2 [sin(th1 + th2), -cos(th1 + th2)]``.
    """
    x = np.asarray(x, dtype=float)
    th1, th2 = x[..., 0], x[..., 1]
    p1 = params.l1 * np.stack([np.sin(th1), -np.cos(th1)], axis=-1)
    p2 = p1 + params.l2 * np.stack([np.sin(th1 + th2), -np.cos(th1 + th2)], axis=-1)
    return p1, p2
