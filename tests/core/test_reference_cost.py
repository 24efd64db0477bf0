"""References and the tracking cost."""

import math

import numpy as np
import pytest

import reference_curve as rc
from cost import TrackingCost
from dynamics import DT


def test_step_reference_switches_at_half_the_horizon():
    x_ref, u_ref = rc.step_reference(T=30.5)
    assert x_ref.shape == (6100, 4) and u_ref.shape == (6100,)
    np.testing.assert_allclose(x_ref[3049], 0.0, atol=1e-12)
    np.testing.assert_allclose(x_ref[3050], [math.pi / 2, -math.pi / 2, 0, 0])
    assert u_ref[3049] == 0.0 and u_ref[3050] == pytest.approx(14.715)


def test_trapezoidal_profile_is_continuous_and_has_three_thirds():
    tau = np.linspace(0, 1, 300001)
    s, ds = rc.trapezoidal_profile(tau)
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0, abs=1e-15)
    assert np.max(np.abs(np.diff(s))) < 1e-5 and np.max(np.abs(np.diff(ds))) < 1e-4  # s, ds continuous
    # the rate is the integral of the path: compare with the trapezoid rule
    np.testing.assert_allclose(np.cumsum(ds[:-1] + ds[1:]) / 2 * (tau[1] - tau[0]), s[1:], atol=1e-9)
    acc = np.gradient(ds, tau)
    thirds = [(tau > 0.01) & (tau < 0.32), (tau > 0.35) & (tau < 0.65), (tau > 0.68) & (tau < 0.99)]
    np.testing.assert_allclose(acc[thirds[0]], 4.5, rtol=1e-6)
    np.testing.assert_allclose(acc[thirds[1]], 0.0, atol=1e-6)
    np.testing.assert_allclose(acc[thirds[2]], -4.5, rtol=1e-6)


def test_smooth_reference_velocities_are_the_derivative_of_the_positions():
    x_ref, u_ref = rc.smooth_reference()
    t = np.arange(6100) * DT
    np.testing.assert_allclose(x_ref[t < 13.0], 0.0, atol=1e-12)
    np.testing.assert_allclose(x_ref[t > 17.5], np.tile([math.pi / 2, -math.pi / 2, 0, 0], (np.sum(t > 17.5), 1)),
                               atol=1e-12)
    dq = np.gradient(x_ref[:, :2], DT, axis=0)
    np.testing.assert_allclose(dq[1:-1], x_ref[1:-1, 2:], atol=2e-3)
    assert x_ref[:, 2].max() == pytest.approx(1.5 * (math.pi / 2) / 4.5)
    assert u_ref[-1] == pytest.approx(14.715) and np.all(np.diff(u_ref) >= 0)


@pytest.mark.parametrize("t_start, t_end", [(-1.0, 5.0), (13.0, 31.0), (5.0, 5.0), (8.0, 2.0), (math.nan, 3.0)])
def test_transition_window_outside_the_horizon_is_rejected(t_start, t_end):
    with pytest.raises(ValueError, match=r"transition window \[t_start, t_end\]"):
        rc.smooth_reference(T=30.5, t_start=t_start, t_end=t_end)


def test_invalid_horizon_is_rejected():
    with pytest.raises(ValueError, match="T must hold at least two samples"):
        rc.step_reference(T=0.001)
    with pytest.raises(ValueError, match="T must be a finite number of seconds, got inf"):
        rc.step_reference(T=math.inf)


def random_trajectory(rng, N=40):
    return rng.normal(size=(N, 4)), rng.normal(size=N - 1)


def make_cost(rng, N=40):
    x_ref, u_ref = rng.normal(size=(N, 4)), rng.normal(size=N)
    L = rng.normal(size=(4, 4))
    return TrackingCost(x_ref, u_ref, Q=L @ L.T, R=[[0.7]], QT=np.diag([3.0, 2.0, 1.0, 0.5]))


def test_cost_gradients_match_finite_differences():
    rng = np.random.default_rng(1)
    c = make_cost(rng)
    x, u = random_trajectory(rng)
    g = c.gradients(x, u)
    h = 1e-6
    for k in (0, 17, 38):
        for i in range(4):
            e = np.zeros_like(x)
            e[k, i] = h
            assert (c.total(x + e, u) - c.total(x - e, u)) / (2 * h) == pytest.approx(g.q[k, i], rel=1e-6, abs=1e-8)
        e = np.zeros_like(u)
        e[k] = h
        assert (c.total(x, u + e) - c.total(x, u - e)) / (2 * h) == pytest.approx(g.r[k, 0], rel=1e-6, abs=1e-8)
    e = np.zeros_like(x)
    e[-1, 2] = h
    assert (c.total(x + e, u) - c.total(x - e, u)) / (2 * h) == pytest.approx(g.qT[2], rel=1e-6)


def test_cost_sums_stages_to_n_minus_2_and_the_terminal_at_n_minus_1():
    N = 5
    x_ref, u_ref = np.zeros((N, 4)), np.zeros(N)
    c = TrackingCost(x_ref, u_ref, Q=np.eye(4), R=[[2.0]], QT=3 * np.eye(4))
    x = np.ones((N, 4))
    u = np.ones(N - 1)
    # 4 stages of 1/2 (4 + 2) plus the terminal 1/2 * 3 * 4
    assert c.total(x, u) == pytest.approx(4 * 3.0 + 6.0)


def test_cost_difference_equals_difference_of_totals():
    rng = np.random.default_rng(2)
    c = make_cost(rng)
    x, u = random_trajectory(rng)
    x2, u2 = x + 1e-3 * rng.normal(size=x.shape), u + 1e-3 * rng.normal(size=u.shape)
    assert c.difference(x2, u2, x, u) == pytest.approx(c.total(x2, u2) - c.total(x, u), rel=1e-9)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(Q=np.eye(3)), r"Q must have shape \(4, 4\), got \(3, 3\)"),
        (dict(Q=np.diag([1.0, -1.0, 1.0, 1.0])), "Q must be positive semidefinite"),
        (dict(Q=np.triu(np.ones((4, 4)))), "Q must be symmetric"),
        (dict(R=[[0.0]]), "R must be positive definite, got 0.0"),
        (dict(QT=np.full((4, 4), np.nan)), "QT must be finite"),
        (dict(u_ref=np.zeros(9)), r"u_ref must have shape \(10,\), got \(9,\)"),
        (dict(x_ref=np.zeros((10, 3))), r"x_ref must have shape \(N, 4\)"),
    ],
)
def test_invalid_cost_is_rejected(kwargs, message):
    args = dict(x_ref=np.zeros((10, 4)), u_ref=np.zeros(10))
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        TrackingCost(**args)


def test_trajectory_shapes_are_checked():
    c = TrackingCost(np.zeros((10, 4)), np.zeros(10))
    with pytest.raises(ValueError, match=r"u must have shape \(9,\), got \(10,\)"):
        c.check_trajectory(np.zeros((10, 4)), np.zeros(10))
