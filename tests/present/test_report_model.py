"""REPORT.md's model: its equations are SymPy's expressions of ``dynamics.py``, printed, not typed, and the block
form it gives for the Jacobian A_t is the code's."""

import pathlib

import numpy as np
import pytest
import sympy as sp

import dynamics
from flexlink.app import config
from flexlink.present import report_model

ROOT = pathlib.Path(__file__).resolve().parents[2]
NAMES = {"th1": r"\theta_{1}", "th2": r"\theta_{2}", "dth1": r"\dot{\theta}_{1}", "dth2": r"\dot{\theta}_{2}",
         "lc1": "l_{c1}", "lc2": "l_{c2}", "dt": r"\Delta t"}


def rendered(expr):
    """``sympy.latex`` of a model expression, as the report prints it (its own call, not the report's)."""
    sym = dynamics.symbolic_model()
    symbols = list(sym.x) + list(sym.p) + [sym.dt]
    return sp.latex(expr, symbol_names={s: NAMES[str(s)] for s in symbols if str(s) in NAMES}, mat_delim="[")


def test_the_committed_report_holds_the_codes_equations_as_display_math():
    report = (ROOT / "REPORT.md").read_text()
    sym = dynamics.symbolic_model()
    for expr in (sym.M, sym.C, sym.G, sym.F, sym.f[2], sym.f[3], sym.B_euler, sym.dG):
        text = rendered(expr)
        assert text in report, text[:80]
        block = report[report.rindex("$$", 0, report.index(text)) : report.index("$$", report.index(text)) + 2]
        assert block.startswith("$$\n") and block.endswith("\n$$")  # GitHub's display math, on lines of their own
    assert r"2 l_{1} l_{c2} \cos{\left(\theta_{2} \right)}" in rendered(sym.M)  # the kinematics' l1 lc2


def test_a_change_of_the_model_would_change_the_printed_equations():
    sym = dynamics.symbolic_model()
    wrong = sym.M.subs(sym.p[dynamics.PARAM_NAMES.index("lc2")], sym.p[dynamics.PARAM_NAMES.index("l2")])
    assert rendered(wrong) != rendered(sym.M)
    assert rendered(wrong) not in (ROOT / "REPORT.md").read_text()


@pytest.mark.parametrize("s", [1, 3])
def test_the_block_form_of_A_is_the_codes_jacobian(s):
    """A_t = I + dt [[0, I], [dqdd/dq, dqdd/dqd]] with the report's blocks equals dynamics.jacobians."""
    sym = dynamics.symbolic_model()
    d = report_model.derived()
    params = dynamics.PARAMETER_SETS[s]
    args = list(sym.x) + [sym.u] + list(sym.p)
    exprs = {"M": sym.M, "qdd": sym.f[2:, :], "dG": sym.dG, **d}
    fns = {k: sp.lambdify(args, e, "numpy") for k, e in exprs.items()}
    rng = np.random.default_rng(s)
    for _ in range(5):
        x, u = rng.uniform(-2, 2, 4), float(rng.uniform(-5, 5))
        num = lambda k: np.array(fns[k](*x, u, *params.as_array()), dtype=float)  # noqa: E731
        M, qdd = num("M"), num("qdd")
        dqdd_dqd = -np.linalg.solve(M, num("dCqd_dqd"))
        dMq = np.column_stack([np.zeros(2), num("dM_dth2") @ qdd[:, 0]])
        dqdd_dq = -np.linalg.solve(M, num("dCqd_dq") + num("dG") + dMq)
        dt = config.DEFAULT.dt
        A = np.eye(4) + dt * np.block([[np.zeros((2, 2)), np.eye(2)], [dqdd_dq, dqdd_dqd]])
        A_code, B_code = dynamics.jacobians(x, u, params, dt)
        np.testing.assert_allclose(A, A_code, rtol=1e-11, atol=1e-12, err_msg="Wrong A_t block form")
        np.testing.assert_allclose(num("B_in"), [[1.0], [0.0]], atol=1e-12)  # B = [1, 0]'
        np.testing.assert_allclose(dt * np.linalg.solve(M, [[1.0], [0.0]]), B_code[2:], rtol=1e-11)


def test_the_equilibria_and_modes_of_the_discussion(tmp_path):
    """The Discussion's numbers: M12 = M22 at x_eq2 (link 2 hangs below joint 2), one eigenvalue of A is 1 there."""
    cfg = config.DEFAULT
    import equilibrium

    (x1, u1), (x2, u2) = equilibrium.equilibria(cfg.params)
    at2 = report_model.Modes(x2, u2, cfg)
    assert at2.M[0, 1] == pytest.approx(at2.M[1, 1], rel=1e-12) and abs(at2.neutral()) < 1e-9
    at1 = report_model.Modes(x1, u1, cfg)
    assert len(at1.pairs()) == 2 and len(at2.pairs()) == 1 and at1.M[0, 1] > at1.M[1, 1]
    text = "".join(report_model.discussion(cfg))
    (rate, freq), = at2.pairs()
    assert f"{freq:.3g} rad/s decaying at {rate:.3g} 1/s" in text
