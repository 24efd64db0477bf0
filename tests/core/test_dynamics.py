"""Task 0: the model against independent checks.

- M against a kinetic energy typed here from the link kinematics;
- the energy balance dE/dt = qd' ([u, 0] - F qd), with dE/dt taken by
  complex-step differentiation of an energy written here from docs/model.md;
- the Jacobians and Hessians against central finite differences.
"""

import dataclasses

import numpy as np
import pytest

import dynamics
from dynamics import DT, PARAMETER_SETS

SETS = sorted(PARAMETER_SETS)
# every field distinct: a term with the wrong mass or length (m2 for m1, l2 for l1, ...) shows
DISTINCT = dynamics.Params(m1=1.3, m2=0.7, l1=1.1, l2=0.9, lc1=0.45, lc2=0.55, I1=0.21, I2=0.34, f1=0.8, f2=1.2,
                           k=0.6, g=9.7)
PARAMS = {**PARAMETER_SETS, "distinct": DISTINCT}
ALL = [*SETS, "distinct"]
rng = np.random.default_rng(0)


def random_states(n, rng, scale=(np.pi, np.pi, 3.0, 3.0)):
    return rng.uniform(-1, 1, size=(n, 4)) * np.asarray(scale)


def kinematic_mass_matrix(x, p):
    """M from the kinetic energy of the two links, typed independently of dynamics.py."""
    th2 = x[1]
    # Velocity of the centre of mass of link 2 is J2 qd, with J2 in the frame of link 1.
    a = p.I1 + p.m1 * p.lc1**2 + p.I2 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * np.cos(th2))
    b = p.I2 + p.m2 * (p.lc2**2 + p.l1 * p.lc2 * np.cos(th2))
    c = p.I2 + p.m2 * p.lc2**2
    return np.array([[a, b], [b, c]])


def energy(x, p):
    """Total energy of docs/model.md, written with operations that accept complex x."""
    th1, th2, dth1, dth2 = x
    qd = np.array([dth1, dth2])
    th2c = th2
    a = p.I1 + p.m1 * p.lc1**2 + p.I2 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * np.cos(th2c))
    b = p.I2 + p.m2 * (p.lc2**2 + p.l1 * p.lc2 * np.cos(th2c))
    c = p.I2 + p.m2 * p.lc2**2
    kinetic = 0.5 * (a * qd[0] ** 2 + 2 * b * qd[0] * qd[1] + c * qd[1] ** 2)
    gravity = -p.g * (p.m1 * p.lc1 * np.cos(th1) + p.m2 * (p.l1 * np.cos(th1) + p.lc2 * np.cos(th1 + th2)))
    elastic = -p.k * np.cos(th2) ** 3
    return kinetic + gravity + elastic


@pytest.mark.parametrize("param_set", ALL)
def test_mass_matrix_is_symmetric_positive_definite_and_matches_kinematics(param_set):
    p = PARAMS[param_set]
    for x in random_states(50, rng):
        M = dynamics.mass_matrix(x, p)
        np.testing.assert_allclose(M, M.T, atol=0, err_msg="M not symmetric")
        assert np.linalg.eigvalsh(M).min() > 0, f"M not positive definite at {x}"
        np.testing.assert_allclose(M, kinematic_mass_matrix(x, p), rtol=1e-13, err_msg="Wrong M")


@pytest.mark.parametrize("param_set", ALL)
def test_energy_balance_of_continuous_dynamics(param_set):
    p = PARAMS[param_set]
    h = 1e-30  # complex step: exact derivative to machine precision
    for x, u in zip(random_states(50, rng), rng.uniform(-20, 20, 50)):
        xdot = dynamics.continuous_dynamics(x, u, p)
        dE_dt = energy(x + 1j * h * xdot, p).imag / h
        qd = x[2:]
        power = qd @ (np.array([u, 0.0]) - np.diag([p.f1, p.f2]) @ qd)
        assert dE_dt == pytest.approx(power, abs=1e-9), f"energy balance broken at x={x}, u={u}"


@pytest.mark.parametrize("param_set", [1, "distinct"])
def test_coriolis_satisfies_skew_symmetry(param_set):
    # Mdot - 2 C is skew-symmetric for the Christoffel form of C.
    p = PARAMS[param_set]
    for x in random_states(20, rng):
        h = 1e-30
        Mdot = kinematic_mass_matrix(x + 1j * h * np.r_[x[2:], 0, 0], p).imag / h
        N = Mdot - 2 * dynamics.coriolis_matrix(x, p)
        np.testing.assert_allclose(N, -N.T, atol=1e-12)


@pytest.mark.parametrize("param_set", [2, "distinct"])
def test_gravity_vector_is_gradient_of_potential(param_set):
    p = PARAMS[param_set]
    h = 1e-30
    for x in random_states(20, rng):
        x0 = np.r_[x[:2], 0.0, 0.0]  # at rest the energy is the potential
        grad = [energy(x0 + 1j * h * e, p).imag / h for e in np.eye(4)[:2]]
        np.testing.assert_allclose(dynamics.gravity_vector(x, p), grad, rtol=1e-12, atol=1e-12)


def central_differences(fun, z, h):
    cols = [(fun(z + h * e) - fun(z - h * e)) / (2 * h) for e in np.eye(len(z))]
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("param_set", ALL)
def test_jacobians_match_central_differences(param_set, method):
    p = PARAMS[param_set]
    h = 1e-6
    for x, u in zip(random_states(10, rng), rng.uniform(-10, 10, 10)):
        A, B = dynamics.jacobians(x, u, p, DT, method)
        A_fd = central_differences(lambda z: dynamics.step(z, u, p, DT, method), x, h)
        B_fd = central_differences(lambda v: dynamics.step(x, v[0], p, DT, method), np.array([u]), h)
        np.testing.assert_allclose(A, A_fd, atol=1e-8, err_msg=f"Wrong A ({method}, set {param_set})")
        np.testing.assert_allclose(B, B_fd, atol=1e-8, err_msg=f"Wrong B ({method}, set {param_set})")


def test_euler_step_is_x_plus_dt_f():
    p = PARAMETER_SETS[1]
    x, u = np.array([0.4, -0.3, 1.0, -2.0]), 3.0
    np.testing.assert_allclose(dynamics.step(x, u, p), x + DT * dynamics.continuous_dynamics(x, u, p), rtol=1e-15)


def test_rk4_converges_with_fourth_order():
    p = PARAMETER_SETS[1]
    x0, u = np.array([0.4, -0.3, 1.0, -2.0]), 3.0

    def simulate(dt, method):
        x = x0
        for _ in range(round(0.2 / dt)):
            x = dynamics.step(x, u, p, dt, method)
        return x

    exact = simulate(1e-4, "rk4")
    e1 = np.linalg.norm(simulate(0.02, "rk4") - exact)
    e2 = np.linalg.norm(simulate(0.01, "rk4") - exact)
    assert 12 < e1 / e2 < 20, f"RK4 error ratio {e1 / e2:.2f} is not about 16"
    eu1 = np.linalg.norm(simulate(0.02, "euler") - exact)
    eu2 = np.linalg.norm(simulate(0.01, "euler") - exact)
    assert 1.6 < eu1 / eu2 < 2.4, f"Euler error ratio {eu1 / eu2:.2f} is not about 2"


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_step_hessian_matches_differences_of_jacobians(method):
    p = PARAMETER_SETS[3]
    h = 1e-6
    for x, u in zip(random_states(5, rng), rng.uniform(-10, 10, 5)):
        lam = rng.normal(size=4)

        def lam_jac(z):
            A, B = dynamics.jacobians(z[:4], z[4], p, DT, method)
            return lam @ np.hstack([A, B])

        z = np.r_[x, u]
        H_fd = central_differences(lam_jac, z, h)
        H = dynamics.step_hessian(x, u, lam, p, DT, method)
        np.testing.assert_allclose(H, H.T, atol=1e-12, err_msg="Hessian not symmetric")
        np.testing.assert_allclose(H, H_fd, atol=1e-7, err_msg=f"Wrong Hessian ({method})")


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_batch_equals_loop(method):
    p = PARAMETER_SETS[2]
    X = random_states(37, rng)
    U = rng.uniform(-10, 10, 37)
    X_next = dynamics.step(X, U, p, DT, method)
    A, B = dynamics.jacobians(X, U, p, DT, method)
    assert X_next.shape == (37, 4) and A.shape == (37, 4, 4) and B.shape == (37, 4, 1)
    for i in range(37):
        np.testing.assert_array_equal(X_next[i], dynamics.step(X[i], U[i], p, DT, method))
        A_i, B_i = dynamics.jacobians(X[i], U[i], p, DT, method)
        np.testing.assert_array_equal(A[i], A_i)
        np.testing.assert_array_equal(B[i], B_i)


def test_models_are_cached_per_parameter_set_dt_and_method():
    assert dynamics.model() is dynamics.model(PARAMETER_SETS[1], DT, "euler")
    assert dynamics.model(PARAMETER_SETS[1], 0.01) is not dynamics.model()
    assert dynamics.model(method="rk4") is not dynamics.model()


def test_parameter_sets_follow_the_spec():
    assert PARAMETER_SETS[1].as_array().tolist() == [1, 1, 1, 1, 0.5, 0.5, 0.33, 0.33, 1, 1, 0.5, 9.81]
    assert PARAMETER_SETS[2].k == 0.6 and PARAMETER_SETS[3].l1 == 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        PARAMETER_SETS[1].m1 = 2.0


def test_forward_kinematics():
    p = PARAMETER_SETS[3]
    p1, p2 = dynamics.forward_kinematics(np.array([np.pi / 2, -np.pi / 2, 0, 0]), p)
    np.testing.assert_allclose(p1, [p.l1, 0.0], atol=1e-15)
    np.testing.assert_allclose(p2, [p.l1, -p.l2], atol=1e-15)


# --- validation at the boundary -------------------------------------------------


def replace(**kw):
    return dataclasses.replace(PARAMETER_SETS[1], **kw)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("m1", 0.0, r"Params\.m1 must be positive, got 0\.0"),
        ("m2", -1.0, r"Params\.m2 must be positive, got -1\.0"),
        ("l1", 0.0, r"Params\.l1 must be positive"),
        ("lc2", -0.5, r"Params\.lc2 must be positive"),
        ("I1", 0.0, r"Params\.I1 must be positive"),
        ("f2", -0.1, r"Params\.f2 must be non-negative, got -0\.1"),
        ("k", -1.0, r"Params\.k must be non-negative, got -1\.0"),
        ("I2", float("nan"), r"Params\.I2 must be finite, got nan"),
        ("g", float("inf"), r"Params\.g must be finite, got inf"),
        ("m1", "1.0", r"Params\.m1 must be a real number, got '1\.0'"),
    ],
)
def test_invalid_params_are_rejected(field, value, message):
    with pytest.raises(ValueError, match=message):
        replace(**{field: value})


def test_zero_friction_and_stiffness_are_allowed():
    p = replace(f1=0.0, f2=0.0, k=0.0)
    assert p.k == 0.0


@pytest.mark.parametrize("dt, message", [(0.0, "dt must be positive and finite, got 0.0"),
                                         (-1e-3, "dt must be positive and finite, got -0.001"),
                                         (float("nan"), "dt must be positive and finite, got nan"),
                                         (float("inf"), "dt must be positive and finite, got inf"),
                                         ("0.005", "dt must be a real number, got '0.005'")])
def test_invalid_dt_is_rejected(dt, message):
    with pytest.raises(ValueError, match=message):
        dynamics.step(np.zeros(4), 0.0, dt=dt)


@pytest.mark.parametrize(
    "x, u, message",
    [
        (np.zeros(3), 0.0, r"x must have shape \(4,\) or \(n, 4\), got \(3,\)"),
        (np.zeros((5, 3)), np.zeros(5), r"x must have shape \(4,\) or \(n, 4\), got \(5, 3\)"),
        (np.zeros((5, 4)), np.zeros(4), r"u must have shape \(5,\) for x of shape \(5, 4\), got \(4,\)"),
        (np.zeros(4), np.zeros(2), r"u must be a scalar for a single state, got shape \(2,\)"),
        (np.array([0.0, np.nan, 0.0, 0.0]), 0.0, "x must be finite, got NaN or Inf"),
        (np.zeros(4), np.inf, "u must be finite, got NaN or Inf"),
    ],
)
def test_invalid_states_are_rejected(x, u, message):
    with pytest.raises(ValueError, match=message):
        dynamics.step(x, u)
    with pytest.raises(ValueError, match=message):
        dynamics.jacobians(x, u)


def test_invalid_method_and_params_type_are_rejected():
    with pytest.raises(ValueError, match=r"method must be one of \('euler', 'rk4'\), got 'rk45'"):
        dynamics.step(np.zeros(4), 0.0, method="rk45")
    with pytest.raises(ValueError, match="params must be a dynamics.Params, got dict"):
        dynamics.step(np.zeros(4), 0.0, params={"m1": 1.0})
    with pytest.raises(ValueError, match=r"x must have shape \(4,\), got \(2,\)"):
        dynamics.mass_matrix(np.zeros(2))
