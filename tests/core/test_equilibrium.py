"""Equilibria: fixed points of the discrete step and their closed forms (docs/model.md)."""

import math

import numpy as np
import pytest

import dynamics
import equilibrium
from dynamics import PARAMETER_SETS
from flexlink.base.errors import InputError, NumericalError

SETS = sorted(PARAMETER_SETS)


@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("param_set", SETS)
def test_equilibria_are_fixed_points_of_the_step(param_set, method):
    p = PARAMETER_SETS[param_set]
    for x_eq, u_eq in equilibrium.equilibria(p):
        np.testing.assert_allclose(dynamics.step(x_eq, u_eq, p, method=method), x_eq, rtol=0, atol=1e-12)


@pytest.mark.parametrize("param_set", SETS)
def test_second_equilibrium_matches_closed_form(param_set):
    p = PARAMETER_SETS[param_set]
    (_, _), (x_eq2, u_eq2) = equilibrium.equilibria(p)
    np.testing.assert_allclose(x_eq2, [math.pi / 2, -math.pi / 2, 0, 0], atol=1e-12)
    assert u_eq2 == pytest.approx(p.g * (p.m1 * p.lc1 + p.m2 * p.l1), rel=1e-13)


def test_second_equilibrium_torque_of_set_1_is_the_reports():
    (_, _), (_, u_eq2) = equilibrium.equilibria(PARAMETER_SETS[1])
    assert u_eq2 == pytest.approx(14.715, abs=1e-12)


@pytest.mark.parametrize("param_set", SETS)
def test_newton_from_45_degrees_reaches_the_hanging_rest(param_set):
    root = equilibrium.static_equilibrium(0.0, (math.radians(45), 0.0), PARAMETER_SETS[param_set])
    np.testing.assert_allclose(root.q, [0.0, 0.0], atol=1e-12)
    assert root.residual <= equilibrium.TOL
    assert root.iterations < 10
    assert root.history[0][0] == pytest.approx(math.radians(45))
    # Newton converges quadratically: the error at least squares near the root.
    errors = np.linalg.norm(root.history, axis=1)
    assert errors[-2] < 1e-3 and errors[-1] <= max(10 * errors[-2] ** 2, 1e-20)


@pytest.mark.parametrize("param_set", SETS)
def test_hanging_rest_is_asymptotically_stable(param_set):
    p = PARAMETER_SETS[param_set]
    (x_eq1, u_eq1), _ = equilibrium.equilibria(p)
    A, _ = dynamics.jacobians(x_eq1, u_eq1, p)
    assert np.abs(np.linalg.eigvals(A)).max() < 1.0


@pytest.mark.parametrize("theta1_deg", [-60.0, 10.0, 30.0, 75.0, 120.0])
def test_equilibrium_at_any_angle_is_a_fixed_point(theta1_deg):
    p = PARAMETER_SETS[1]
    x_eq, u_eq = equilibrium.equilibrium_at(math.radians(theta1_deg), p)
    assert x_eq[0] == math.radians(theta1_deg)
    np.testing.assert_allclose(dynamics.step(x_eq, u_eq, p), x_eq, atol=1e-12)
    np.testing.assert_allclose(dynamics.gravity_vector(x_eq, p), [u_eq, 0.0], atol=1e-12)


def test_a_pair_that_is_no_equilibrium_is_an_error():
    with pytest.raises(InputError, match=r"is no equilibrium: G2 = "):
        equilibrium.equilibrium_at(math.radians(30), theta2=-math.radians(30))
    x_eq, u_eq = equilibrium.equilibrium_at(math.pi / 2, theta2=-math.pi / 2)
    assert u_eq == pytest.approx(14.715)


def test_root_finding_stops_at_its_iteration_cap():
    with pytest.raises(NumericalError, match="did not converge in 1 iterations") as err:
        equilibrium.static_equilibrium(0.0, (math.radians(45), 0.0), max_iter=1)
    assert err.value.status == "not_converged"
    with pytest.raises(NumericalError, match="Newton on G2 did not converge in 2 iterations"):
        equilibrium.equilibrium_at(math.radians(30), max_iter=2, tol=1e-300)


def test_invalid_equilibrium_arguments_are_rejected():
    with pytest.raises(ValueError, match="theta1 must be finite, got nan"):
        equilibrium.equilibrium_at(float("nan"))
    with pytest.raises(ValueError, match="q0 must be two finite angles"):
        equilibrium.static_equilibrium(0.0, (1.0, 2.0, 3.0))
