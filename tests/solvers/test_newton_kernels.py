"""Newton's fused C sweeps against the chunked CasADi ones (``newton_kernels``), on every parameter set:
each sweep and whole solves, to 1e-13; and the sums of both against the cost of their trajectories."""

import numpy as np
import pytest

import dynamics
import equilibrium
import reference_curve as rc
from cost import TrackingCost
from dynamics import PARAMETER_SETS
from flexlink.solvers import newton
from flexlink.solvers import newton_kernels as nk

TOL = 1e-13  # relative to the largest entry of each array
T = 2.0  # 400 samples


def problem(param_set):
    p = PARAMETER_SETS[param_set]
    x_ref, u_ref = rc.smooth_reference(T, params=p, t_start=0.5, t_end=1.5)
    (x_eq1, u_eq1), _ = equilibrium.equilibria(p)
    cost = TrackingCost(x_ref, u_ref, Q=np.diag([100.0, 100.0, 1.0, 1.0]), R=[[1.0]])
    return cost, x_eq1, np.full(cost.N - 1, u_eq1), p


def close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    assert np.max(np.abs(a - b), initial=0.0) <= TOL * max(1.0, np.max(np.abs(b), initial=0.0))


def runners(model, N, hessian, cost):
    fused, chunked = nk.Fused(model, N, hessian), nk.Chunked(model, N, hessian)
    if not fused.available:
        pytest.skip("no C compiler: the fused sweeps fall back to the chunked ones")
    fused.bind(cost)
    chunked.bind(cost)
    return fused, chunked


# every parameter set with the default Forward Euler, and RK4 (whose Jacobians and Hessian come from CasADi's
# automatic differentiation) on one, each with both Hessians
CASES = [(s, "euler", h) for s in PARAMETER_SETS for h in newton.HESSIANS] + [(2, "rk4", h) for h in newton.HESSIANS]


def _sweeps(runner, x, u, carry, steps):
    """The backward sweep and three rollouts (with the kept Jacobians, computing them, without the direction)."""
    K, sigma = np.empty((steps, 4)), np.empty(steps)
    dJ, min_huu = runner.backward(carry.copy(), x, u, 0.5, K, sigma, keep=True)
    out = [K, sigma, dJ, min_huu]
    for gamma, direction, kept in ((1.0, True, True), (1.0, True, False), (0.3, False, False)):
        x_new, u_new = np.empty_like(x), np.empty(steps)
        du = np.empty(steps) if direction else None
        sums = runner.rollout(x, u, K, sigma, gamma, x_new, u_new, du, kept)
        out += [x_new, u_new, *sums] + ([du] if direction else [])
    return out


@pytest.mark.parametrize("param_set, method, hessian", CASES)
def test_the_fused_sweeps_and_solve_equal_the_chunked_ones(param_set, method, hessian):
    cost, x0, u_init, p = problem(param_set)
    model = dynamics.model(p, method=method)
    fused, chunked = runners(model, cost.N, hessian, cost)
    # each sweep at an iterate away from the optimum
    start = newton.solve(model, cost, x0, u_init, hessian=hessian, max_iter=1)
    carry = nk.end_carry(cost.QT, cost.QT @ (start.x[-1] - cost.x_ref[-1]), hessian == "exact")
    for a, b in zip(_sweeps(fused, start.x, start.u, carry, cost.N - 1),
                    _sweeps(chunked, start.x, start.u, carry, cost.N - 1)):
        close(a, b)
    # whole solves, every iterate and direction
    with_fused, with_chunked = newton.Workspace(model, cost.N, hessian), newton.Workspace(model, cost.N, hessian)
    with_fused.sweeps, with_chunked.sweeps = fused, chunked
    a = newton.solve(model, cost, x0, u_init, hessian=hessian, tol=1e-10, workspace=with_fused)
    b = newton.solve(model, cost, x0, u_init, hessian=hessian, tol=1e-10, workspace=with_chunked)
    assert a.status == b.status == "converged" and a.iterations == b.iterations
    for name in ("x", "u", "cost_history", "descent_norm_history", "dJ_history", "step_sizes", "hessian_scale"):
        close(getattr(a, name), getattr(b, name))
    for da, db in zip(a.directions, b.directions):
        close(da.K, db.K)
        close(da.du, db.du)


@pytest.mark.parametrize("runner", [nk.Fused, nk.Chunked])
def test_the_sums_equal_the_costs_of_the_trajectories(runner):
    # the rollout's sums of the stage costs and of their differences, against the cost computed by numpy from
    # the trajectory the rollout returns (cost.TrackingCost, the terminal terms added by the workspace)
    cost, x0, u_init, p = problem(1)
    model = dynamics.model(p)
    ws = newton.Workspace(model, cost.N)
    ws.sweeps = runner(model, cost.N, "gauss-newton")
    if isinstance(ws.sweeps, nk.Fused) and not ws.sweeps.available:
        pytest.skip("no C compiler")
    start = newton.solve(model, cost, x0, u_init, max_iter=1)
    ws.bind(cost)
    K, sigma, _, _ = ws.backward_sweep(start.x, start.u)
    for gamma, direction in ((1.0, True), (0.3, False)):
        new = ws.rollout(start.x, start.u, K, sigma, gamma, direction)
        assert new.J == pytest.approx(cost.total(new.x, new.u), rel=1e-12)
        assert new.decrease == pytest.approx(cost.difference(new.x, new.u, start.x, start.u), rel=1e-12)
