"""REPORT.md's Task 0: the model as the code derives it (``dynamics.symbolic_model``, printed with
``sympy.latex`` as display math, so that the document shows the code's equations and cannot drift from
them), the parameters with units, the equilibria and how they are found, and what the linearizations at the
two equilibria say about the tasks that follow."""

import functools

import numpy as np

import dynamics
import equilibrium
from dynamics import PARAM_NAMES
from flexlink.present.report_figures import math

UNITS = {"m1": "kg", "m2": "kg", "l1": "m", "l2": "m", "lc1": "m", "lc2": "m", "I1": "kg m²", "I2": "kg m²",
         "f1": "N m s/rad", "f2": "N m s/rad", "k": "N m/rad", "g": "m/s²"}
MEANING = {"m1": "mass of link 1", "m2": "mass of link 2", "l1": "length of link 1", "l2": "length of link 2",
           "lc1": "joint 1 to the centre of mass of link 1", "lc2": "joint 2 to the centre of mass of link 2",
           "I1": "inertia of link 1 about its centre of mass", "I2": "inertia of link 2 about its centre of mass",
           "f1": "viscous friction of joint 1", "f2": "viscous friction of joint 2",
           "k": "stiffness of the elastic joint", "g": "gravity"}
LATEX_NAMES = {"th1": r"\theta_{1}", "th2": r"\theta_{2}", "dth1": r"\dot{\theta}_{1}", "dth2": r"\dot{\theta}_{2}",
               "lc1": "l_{c1}", "lc2": "l_{c2}", "dt": r"\Delta t", "u": "u"}  # the others print as SymPy does


def latex(expr):
    """``sympy.latex`` of an expression of ``dynamics.symbolic_model`` with the report's symbol names."""
    import sympy as sp

    sym = dynamics.symbolic_model()
    symbols = list(sym.x) + [sym.u] + list(sym.p) + [sym.dt]
    names = {s: LATEX_NAMES[str(s)] for s in symbols if str(s) in LATEX_NAMES}
    return sp.latex(expr, symbol_names=names, mat_delim="[")


@functools.lru_cache(maxsize=1)
def derived():
    """The blocks of the Jacobian ``A_t`` in terms of the code's ``M``, ``C``, ``G``, ``F`` (SymPy):
    ``{"dCqd_dqd": d(C qd)/d qd + F, "dCqd_dq": d(C qd)/dq, "dM_dth2": dM/d th2, "B_in": M d qdd/du}``."""
    import sympy as sp

    sym = dynamics.symbolic_model()
    q, qd = sp.Matrix(sym.x[:2]), sp.Matrix(sym.x[2:])
    Cqd = sym.C * qd
    return {"dCqd_dqd": sp.simplify(Cqd.jacobian(qd) + sym.F), "dCqd_dq": sp.simplify(Cqd.jacobian(q)),
            "dM_dth2": sp.simplify(sym.M.diff(sym.x[1])), "B_in": sp.simplify(sym.M * sym.f[2:, :].jacobian([sym.u]))}


def equations():
    """``[(name, latex)]``: the display equations of the model, each generated from the code's expressions."""
    sym = dynamics.symbolic_model()
    d = derived()
    return [("M", "M(q) = " + latex(sym.M)), ("C", r"C(q, \dot{q}) = " + latex(sym.C)),
            ("G", "G(q) = " + latex(sym.G)), ("F", "F = " + latex(sym.F)), ("B", "B = " + latex(d["B_in"])),
            ("qdd1", r"\ddot{\theta}_{1} = " + latex(sym.f[2])), ("qdd2", r"\ddot{\theta}_{2} = " + latex(sym.f[3])),
            ("B_t", r"B_t = \frac{\partial x_{k+1}}{\partial u_k} = " + latex(sym.B_euler)),
            ("dCqd_dqd", r"\frac{\partial (C \dot{q})}{\partial \dot{q}} + F = " + latex(d["dCqd_dqd"])),
            ("dCqd_dq", r"\frac{\partial (C \dot{q})}{\partial q} = " + latex(d["dCqd_dq"])),
            ("dM_dth2", r"\frac{\partial M}{\partial \theta_{2}} = " + latex(d["dM_dth2"])),
            ("dG", r"\frac{\partial G}{\partial q} = " + latex(sym.dG))]


def method(cfg):
    """Task 0's Method: the equations of motion, the state-space form, the Euler step and its Jacobians."""
    eq = dict(equations())
    step = ("Forward Euler" if cfg.method == "euler" else "RK4 (fourth-order Runge-Kutta; the Euler step below is "
            "the default)")
    return ["### Method\n",
            "The state is $x = [\\theta_1, \\theta_2, \\dot\\theta_1, \\dot\\theta_2]^\\top$ (rad, rad, rad/s, rad/s): "
            "θ₁ is link 1's angle from the downward vertical, θ₂ link 2's angle relative to link 1; the input is the "
            "torque u = τ [N m] on joint 1, and joint 2 is passive with a non-linear spring. SymPy derives the "
            "equations of motion once (`dynamics.symbolic_model`), and every numeric function (the step, its "
            "Jacobians, the Newton and MPC kernels) is generated from that one derivation. The equations below are "
            "those expressions, printed by `sympy.latex`:\n",
            math(r"M(q)\,\ddot q + C(q,\dot q)\,\dot q + F\,\dot q + G(q) = B\,u, \qquad "
                  r"q = [\theta_1, \theta_2]^\top"),
            math(eq["M"]), math(eq["C"]), math(eq["G"]), math(eq["F"] + r", \qquad " + eq["B"]),
            "M₁₁'s cross term is `2 l1 lc2 cos θ₂` (the distance to link 2's centre of mass, not its length), and "
            "the elastic torque `3 k sin θ₂ cos² θ₂` in G₂ is the gradient of the potential `-k cos³ θ₂`. With "
            "M⁻¹ in closed form (adjugate over determinant) the continuous state-space model "
            "$\\dot x = f(x, u) = [\\dot q;\\ M(q)^{-1}(B u - C \\dot q - F \\dot q - G)]$ has the accelerations\n",
            math(eq["qdd1"]), math(eq["qdd2"]),
            f"**Discrete time** ({step}, `dt` = Δt = {cfg.dt:g} s): "
            "$x_{k+1} = f_d(x_k, u_k) = x_k + \\Delta t\\, f(x_k, u_k)$, and a horizon of T seconds has "
            "N = round(T / Δt) samples. Its Jacobians along a trajectory, $A_t = \\partial f_d/\\partial x$ and "
            "$B_t = \\partial f_d/\\partial u$ at $(x_t, u_t)$, are SymPy's `jacobian` of that step. B_t is\n",
            math(eq["B_t"]),
            "A_t's expression is long (about 8,500 characters of LaTeX); the code's equals this block form, which "
            "the tests check at random states:\n",
            math(r"A_t = I_4 + \Delta t \begin{bmatrix} 0 & I_2 \\ \partial \ddot q/\partial q & "
                  r"\partial \ddot q/\partial \dot q \end{bmatrix}, \quad \frac{\partial \ddot q}{\partial \dot q} = "
                  r"-M^{-1}\left(\frac{\partial (C \dot{q})}{\partial \dot{q}} + F\right), \quad "
                  r"\frac{\partial \ddot q}{\partial q} = -M^{-1}\left(\frac{\partial (C \dot{q})}{\partial q} + "
                  r"\frac{\partial G}{\partial q} + \left[0,\ \frac{\partial M}{\partial \theta_{2}} \ddot q\right]"
                  r"\right)"),
            math(eq["dCqd_dqd"]), math(eq["dCqd_dq"]), math(eq["dM_dth2"] + r", \qquad " + eq["dG"])]


def parameters(cfg):
    """The parameter table of the run's set."""
    p = cfg.params
    rows = "\n".join(f"| `{name}` | {MEANING[name]} | {getattr(p, name):g} | {UNITS[name]} |" for name in PARAM_NAMES)
    return [f"Parameter set {cfg.param_set}:\n",
            "| parameter | meaning | value | unit |\n|---|---|---|---|\n" + rows + "\n"]


def _deg(x):
    return ", ".join(f"{v:g}°" for v in np.degrees(x[:2]).round(4))


def equilibria_text(cfg):
    """How the two equilibria are found, with the run's values."""
    (x1, u1), (x2, u2) = equilibrium.equilibria(cfg.params)
    start = ", ".join(f"{v:g}°" for v in np.degrees(equilibrium.Q_START))
    p = cfg.params
    return [f"**Equilibria** (`equilibrium.py`). At rest the model reduces to G(q) = B u. `x_eq1 = [{_deg(x1)}, 0, 0]` "
            f"with `u_eq1 = {u1:g} N m`: Newton's method on G(q) − B u = 0 with u = 0, from q = ({start}), until the "
            f"residual is below {equilibrium.TOL:g} N m. `x_eq2 = [{_deg(x2)}, 0, 0]` with "
            f"`u_eq2 = {u2:.6g} N m`: θ₁ = 90° is given, θ₂ solves G₂(θ₁, θ₂) = 0 by Newton from θ₂ = −θ₁ (link 2 "
            "hanging, where the spring's torque also vanishes), and u = G₁, which is "
            f"g (m₁ l_c1 + m₂ l₁) = {p.g * (p.m1 * p.lc1 + p.m2 * p.l1):.6g} N m.\n"]


class Modes:
    """The linearization's modes at an equilibrium: continuous-time rates ``ln|lambda| / dt`` [1/s] and
    frequencies ``arg(lambda) / dt`` [rad/s] of the eigenvalues of ``A`` (Euler step)."""

    def __init__(self, x, u, cfg):
        A, B = dynamics.jacobians(x, u, cfg.params, cfg.dt, cfg.method)
        eig = np.linalg.eigvals(A)
        self.rates = np.log(np.abs(eig)) / cfg.dt
        self.freqs = np.angle(eig) / cfg.dt
        self.M = dynamics.mass_matrix(x, cfg.params)

    def pairs(self):
        """``[(rate, frequency)]`` of the oscillatory pairs, the fastest first: decay rate [1/s], frequency
        [rad/s]."""
        k = [i for i in range(len(self.freqs)) if self.freqs[i] > 1e-9]
        return sorted(((float(-self.rates[i]), float(self.freqs[i])) for i in k), key=lambda p: -p[1])

    def neutral(self):
        """The rate closest to zero [1/s]."""
        return float(self.rates[np.argmin(np.abs(self.rates))])


def discussion(cfg):
    """Task 0's Discussion, from the linearizations at the two equilibria."""
    (x1, u1), (x2, u2) = equilibrium.equilibria(cfg.params)
    m1, m2 = Modes(x1, u1, cfg), Modes(x2, u2, cfg)
    at1 = " and ".join(f"{w:.3g} rad/s (decaying at {r:.3g} 1/s)" for r, w in m1.pairs())
    (r2, w2), = m2.pairs()
    return ["### Discussion\n",
            f"Linearized at x_eq1 (both links hanging) the arm has two swinging modes without control, at {at1}: "
            f"the slower one hardly decays, but the torque reaches both (M₁₂ = {m1.M[0, 1]:.4g} ≠ M₂₂ = "
            f"{m1.M[1, 1]:.4g} kg m²). At x_eq2 one swinging mode is left, at {w2:.3g} rad/s decaying at "
            f"{r2:.3g} 1/s, and one eigenvalue of A is 1 (to {abs(m2.neutral()) * cfg.dt:.0e}): turning link 1 while "
            "link 2 keeps hanging meets no restoring torque to first order, since gravity on the horizontal link 1 "
            f"and the spring at −90° are both stationary there. At x_eq2 also M₁₂ = M₂₂ = {m2.M[0, 1]:.4g} kg m²: "
            "the torque on joint 1 gives link 2's absolute angle θ₁ + θ₂ no acceleration, so a controller reaches "
            "link 2's swing there only through the friction of joint 2. These facts set the limits of Tasks 3 and "
            "4: a tracker settles as fast as it removes the error before the arm reaches x_eq2, and the heavier "
            "sets, whose swing at x_eq2 decays more slowly, need weights of their own (Studies, *The tracking "
            "weights*).\n"]


def section(cfg):
    """Task 0's section: Method, parameters, equilibria, Discussion."""
    return (["## Task 0: the model (report, chapter 1)\n"] + method(cfg) + parameters(cfg) + equilibria_text(cfg)
            + discussion(cfg))
