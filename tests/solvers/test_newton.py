"""Newton's method for optimal control against an independent solver and its own guarantees."""

import numpy as np
import pytest

import dynamics
import equilibrium
import reference_curve as rc
from cost import TrackingCost
from dynamics import PARAMETER_SETS
from flexlink.solvers import newton
from flexlink.solvers.ocp_ipopt import solve_ipopt
from reference import costates, reduced_gradient

T_SHORT = 2.0  # 400 samples: each solve takes milliseconds
ARMIJO_ROUNDING = 1e-14  # the rounding of a rollout's cost, relative to J: what an accepted step may exceed by
# Armijo's gamma0, beta and c: the report's for Gauss-Newton; c = 1/4 for the exact Hessian (docs/model.md)
SPEC_ARMIJO = {"gauss-newton": newton.Armijo(gamma0=1.0, beta=0.7, c=0.5),
               "exact": newton.Armijo(gamma0=1.0, beta=0.7, c=0.25)}


def short_problem(kind, param_set=1, Q=(100.0, 100.0, 1.0, 1.0), R=1.0):
    p = PARAMETER_SETS[param_set]
    if kind == "step":
        x_ref, u_ref = rc.step_reference(T_SHORT, params=p)
    else:
        x_ref, u_ref = rc.smooth_reference(T_SHORT, params=p, t_start=0.5, t_end=1.5)
    (x_eq1, u_eq1), _ = equilibrium.equilibria(p)
    return TrackingCost(x_ref, u_ref, Q=np.diag(Q), R=[[R]]), x_eq1, np.full(len(u_ref) - 1, u_eq1), p


@pytest.mark.parametrize("hessian", newton.HESSIANS)
@pytest.mark.parametrize("kind", ["step", "smooth"])
def test_newton_optimum_equals_ipopt_optimum(kind, hessian):
    cost, x0, u_init, p = short_problem(kind)
    res = newton.solve(dynamics.model(p), cost, x0, u_init, hessian=hessian, max_iter=50)
    assert res.status == "converged", res.message
    ip = solve_ipopt(cost, x0, np.tile(x0, (cost.N, 1)), u_init, params=p)
    assert ip.success, ip.status
    assert res.cost == pytest.approx(ip.cost, rel=1e-7)
    np.testing.assert_allclose(res.u, ip.u, atol=1e-4)
    np.testing.assert_allclose(res.x, ip.x, atol=1e-5)


def test_newton_optimum_equals_ipopt_optimum_for_set_3_with_rk4():
    cost, x0, u_init, p = short_problem("smooth", param_set=3)
    res = newton.solve(dynamics.model(p, method="rk4"), cost, x0, u_init, max_iter=50)
    ip = solve_ipopt(cost, x0, np.tile(x0, (cost.N, 1)), u_init, params=p, method="rk4")
    assert res.converged and ip.success
    assert res.cost == pytest.approx(ip.cost, rel=1e-7)


def test_costate_gradient_matches_finite_differences():
    cost, x0, u_init, p = short_problem("step")
    rng = np.random.default_rng(3)
    u = u_init + rng.normal(scale=2.0, size=u_init.shape)

    def J(v):
        from dynamics import closed_loop_rollout
        x, _ = closed_loop_rollout(x0, np.zeros((len(v), 4)), v, np.zeros((len(v), 4)), params=p)
        return cost.total(x, v), x

    J0, x = J(u)
    grad = reduced_gradient(dynamics.model(p), cost, x, u)
    h = 1e-5
    for k in (0, 57, 200, 398):
        e = np.zeros_like(u)
        e[k] = h
        fd = (J(u + e)[0] - J(u - e)[0]) / (2 * h)
        assert grad[k] == pytest.approx(fd, rel=1e-6, abs=1e-6), f"Wrong dJ/du at k = {k}"


@pytest.mark.parametrize("hessian", newton.HESSIANS)
def test_every_accepted_step_satisfies_armijo_and_the_cost_decreases(hessian):
    cost, x0, u_init, p = short_problem("step")
    res = newton.solve(dynamics.model(p), cost, x0, u_init, hessian=hessian, max_iter=50)
    arm = SPEC_ARMIJO[hessian]  # the specification's numbers, not the code's
    assert res.converged
    if hessian == "gauss-newton":  # a step was rejected: the check of c below has teeth
        assert any(len(trials) > 1 for trials in res.armijo_trials)
    J = res.cost_history
    slack = ARMIJO_ROUNDING * np.abs(J[:-1])
    assert np.all(np.diff(J) <= slack), "cost not monotonically decreasing"
    assert J[-1] < 0.5 * J[0]
    for k, (gamma, trials) in enumerate(zip(res.step_sizes, res.armijo_trials)):
        dJ = res.dJ_history[k]
        assert dJ < 0, f"not a descent direction at iteration {k}"
        assert J[k + 1] <= J[k] + arm.c * gamma * dJ + slack[k] * (1 + 1e-12)
        # trials are gamma0 beta^j, all rejected but the last
        np.testing.assert_allclose(trials[:, 0], arm.gamma0 * arm.beta ** np.arange(len(trials)))
        assert trials[-1, 0] == gamma and trials[-1, 1] == pytest.approx(J[k + 1], rel=1e-13)
        for g, Jg in trials[:-1]:
            assert Jg > J[k] + arm.c * g * dJ + slack[k] * (1 - 1e-12)
    # every recorded iterate is a feasible trajectory of the model
    from dynamics import step
    for x, u in zip(res.x_history, res.u_history):
        np.testing.assert_allclose(step(x[:-1], u, p), x[1:], atol=1e-12)


def test_exact_hessian_converges_in_fewer_iterations_with_a_quadratic_tail():
    cost, x0, u_init, p = short_problem("step", Q=(100.0, 100.0, 0.1, 0.1), R=0.1)
    # (with these weights Gauss-Newton's linear tail reaches tol = 1e-6 where the
    # predicted decrease nears the rounding level of J: tol = 1e-5 keeps it clear)
    gn = newton.solve(dynamics.model(p), cost, x0, u_init, max_iter=50, tol=1e-5)
    ex = newton.solve(dynamics.model(p), cost, x0, u_init, hessian="exact", max_iter=50, tol=1e-10)
    assert gn.converged and ex.converged
    assert ex.iterations < gn.iterations  # even to a tolerance 1e5 times tighter
    n = ex.descent_norm_history
    # quadratic: each of the last steps at least squares the norm (relative to its first value)
    assert n[-1] < 1e-10 and n[-1] <= 10 * n[-2] ** 2 and n[-2] <= 10 * n[-3] ** 2
    assert np.all(ex.hessian_scale[-3:] == 1.0)  # the exact Hessian, not the Gauss-Newton fallback
    assert ex.cost == pytest.approx(gn.cost, rel=1e-10)


def test_gauss_newton_result_holds_the_history():
    cost, x0, u_init, p = short_problem("smooth")
    res = newton.solve(dynamics.model(p), cost, x0, u_init, tol=1e-7)
    k = res.iterations
    assert res.converged and res.descent_norm_history[-1] <= 1e-7
    assert len(res.cost_history) == k + 1 and len(res.step_sizes) == k and len(res.armijo_trials) == k
    assert len(res.x_history) == k + 1 and len(res.directions) == k + 1
    assert res.x is res.x_history[-1] and res.solve_time_s > 0


def test_max_iter_keeps_the_best_iterate():
    cost, x0, u_init, p = short_problem("step")
    res = newton.solve(dynamics.model(p), cost, x0, u_init, max_iter=2)
    assert res.status == "max_iter" and not res.converged and res.iterations == 2
    assert res.cost == min(res.cost_history) == pytest.approx(cost.total(res.x, res.u), rel=1e-14)
    assert "after 2 iterations" in res.message


def test_line_search_failure_is_reported_with_the_best_iterate():
    cost, x0, u_init, p = short_problem("step")
    res = newton.solve(dynamics.model(p), cost, x0, u_init, armijo=newton.Armijo(c=0.999, max_backtracks=0))
    assert res.status == "line_search_failed"
    assert res.iterations == 0 and len(res.armijo_trials) == 1
    np.testing.assert_array_equal(res.u, u_init)


@pytest.mark.parametrize("hessian", newton.HESSIANS)
def test_newton_converges_close_to_machine_precision(hessian):
    cost, x0, u_init, p = short_problem("step", Q=(100.0, 100.0, 0.1, 0.1), R=0.1)
    res = newton.solve(dynamics.model(p), cost, x0, u_init, hessian=hessian, tol=1e-11, max_iter=100)
    assert res.converged, res.message
    grad = reduced_gradient(dynamics.model(p), cost, res.x, res.u)
    assert np.linalg.norm(grad) < 1e-9 * np.sqrt(cost.N)


def test_divergence_is_reported():
    cost, x0, u_init, p = short_problem("step")
    res = newton.solve(dynamics.model(p), cost, x0, np.full_like(u_init, 1e200))
    assert res.status == "diverged" and "not finite" in res.message


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(hessian="bfgs"), r"hessian must be one of \('gauss-newton', 'exact'\), got 'bfgs'"),
        (dict(tol=0.0), "tol must be a positive number, got 0.0"),
        (dict(max_iter=-1), "max_iter must be a non-negative integer, got -1"),
        (dict(x0=np.zeros(3)), r"x0 must be a finite array of shape \(4,\)"),
        (dict(u_init=np.zeros(5)), r"u_init must be a finite array of shape \(399,\), got shape \(5,\)"),
    ],
)
def test_bad_arguments_are_rejected(kwargs, message):
    cost, x0, u_init, p = short_problem("step")
    args = dict(model=dynamics.model(p), cost=cost, x0=x0, u_init=u_init)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        newton.solve(**args)


@pytest.mark.parametrize("field, value, message", [("beta", 1.0, r"Armijo.beta must be in \(0, 1\), got 1.0"),
                                                   ("c", 0.0, r"Armijo.c must be in \(0, 1\), got 0.0"),
                                                   ("gamma0", 2.0, r"Armijo.gamma0 must be in \(0, 1\], got 2.0"),
                                                   ("max_backtracks", -1, "max_backtracks must be a non-negative")])
def test_bad_armijo_parameters_are_rejected(field, value, message):
    with pytest.raises(ValueError, match=message):
        newton.Armijo(**{field: value})


@pytest.mark.slow
def test_full_task2_problem_matches_ipopt():
    x_ref, u_ref = rc.smooth_reference()
    (x_eq1, u_eq1), _ = equilibrium.equilibria()
    cost = TrackingCost(x_ref, u_ref)
    u_init = np.full(cost.N - 1, u_eq1)
    res = newton.solve(dynamics.model(), cost, x_eq1, u_init)
    ip = solve_ipopt(cost, x_eq1, np.tile(x_eq1, (cost.N, 1)), u_init)
    assert res.converged and ip.success
    assert res.cost == pytest.approx(ip.cost, rel=1e-9)


def test_armijo_test_is_relaxed_only_by_rounding():
    J, dJ, c, gamma = 1e4, -1e-3, 0.5, 1.0
    line = c * gamma * dJ
    assert newton.armijo_accepts(line, gamma, dJ, J, c)
    assert newton.armijo_accepts(line + 0.5 * ARMIJO_ROUNDING * J, gamma, dJ, J, c)
    assert not newton.armijo_accepts(line + 10 * ARMIJO_ROUNDING * J, gamma, dJ, J, c)
    assert not newton.armijo_accepts(1e-6 * J, gamma, dJ, J, c)  # an increase is never accepted


def _slope_by_finite_differences(ws, x, u, K, sigma, h):
    """Central difference of J(gamma) of the closed-loop update at gamma = 0."""
    plus = ws.rollout(x, u, K, sigma, h)[3]
    minus = ws.rollout(x, u, K, sigma, -h)[3]
    return (plus - minus) / (2 * h)


@pytest.mark.vm_slow
@pytest.mark.parametrize("T", [30.5, 200.0])
def test_closed_loop_slope_matches_finite_differences_on_long_horizons(T):
    x_ref, u_ref = rc.smooth_reference(T, t_start=13.0 * T / 30.5, t_end=17.5 * T / 30.5)
    (x_eq1, u_eq1), _ = equilibrium.equilibria()
    cost = TrackingCost(x_ref, u_ref)
    model = dynamics.model()
    ws = newton.Workspace(model, cost.N)
    res = newton.solve(model, cost, x_eq1, np.full(cost.N - 1, u_eq1), max_iter=3, workspace=ws)
    ws.bind(cost)
    for k in range(len(res.directions)):
        d = res.directions[k]
        x, u = res.x_history[k], res.u_history[k]
        fd = _slope_by_finite_differences(ws, x, u, d.K[:, 0, :], d.sigma, 1e-6)
        assert d.dJ < 0, f"not a descent direction at iteration {k}"
        assert d.dJ == pytest.approx(fd, rel=1e-5), f"Wrong dJ at iteration {k}, T = {T}"
        if T == 200.0 and k == 2:
            # the open-loop costates of this iterate are huge: their slope is off by orders of magnitude
            lam, grad = costates(*_jacobians(model, x, u), cost.gradients(x, u))
            assert np.abs(lam).max() > 1e15 and abs(grad @ d.du - fd) > 100 * abs(fd)


def _jacobians(model, x, u):
    A, B = dynamics.jacobians(x[:-1], u)
    return A, B


@pytest.mark.slow
@pytest.mark.parametrize("hessian", newton.HESSIANS)
@pytest.mark.parametrize("T", [150.0, 200.0])
def test_newton_converges_on_long_horizons_to_the_ipopt_optimum(T, hessian):
    x_ref, u_ref = rc.smooth_reference(T, t_start=13.0 * T / 30.5, t_end=17.5 * T / 30.5)
    (x_eq1, u_eq1), _ = equilibrium.equilibria()
    cost = TrackingCost(x_ref, u_ref)
    u_init = np.full(cost.N - 1, u_eq1)
    res = newton.solve(dynamics.model(), cost, x_eq1, u_init, hessian=hessian, max_iter=50)
    assert res.converged, res.message
    ip = solve_ipopt(cost, x_eq1, np.tile(x_eq1, (cost.N, 1)), u_init)
    assert ip.success, ip.status
    assert res.cost == pytest.approx(ip.cost, rel=1e-9)


def test_a_cost_that_overflows_is_said_as_such_not_as_a_rollout_that_is_not_finite():
    model = dynamics.model(dynamics.PARAMETER_SETS[1])
    N = 50
    x_ref, u_ref = np.zeros((N, 4)), np.full(N, 1.0)  # u_init = 0 is 1 N m off the reference
    c = TrackingCost(x_ref, u_ref, np.eye(4), np.array([[1e308]]), np.eye(4))
    result = newton.solve(model, c, np.zeros(4), np.zeros(N - 1))
    assert result.status == "diverged" and result.message.startswith("the cost of u_init's rollout overflows")
