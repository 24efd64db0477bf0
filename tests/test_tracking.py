"""Tracking pieces of Tasks 3 and 4: closed loops, metrics, perturbations, scenarios."""

import numpy as np
import pytest

import dynamics
import tracking
from equilibrium import equilibria


def test_tvlqr_closed_loop_from_a_perturbation_converges(short_nominal):
    nom = short_nominal
    K = tracking.task3_gains(nom)
    closed = tracking.simulate_gains(nom, K, np.array([0.3, 0.2, 0.3, 0.2]))
    m = tracking.metrics(nom, closed)
    e = tracking.error_norms(nom, closed)
    assert m.final_error < 0.02 * m.max_error
    assert e[-200:].max() < 0.1 * e[:200].max()
    # the commanded torque is the TV-LQR law
    np.testing.assert_allclose(closed.u, nom.u + np.einsum("ti,ti->t", K[:, 0], closed.x[:-1] - nom.x[:-1]))


def test_gain_simulation_equals_step_by_step_simulation(short_nominal):
    nom = short_nominal
    K = tracking.task3_gains(nom)
    delta = np.array([0.2, -0.1, 0.0, 0.3])
    fast = tracking.simulate_gains(nom, K, delta)
    slow = tracking.simulate_controller(nom, lambda t, dx: (nom.u[t] + K[t, 0] @ dx, 0), delta)
    np.testing.assert_allclose(fast.x, slow.x, atol=1e-12)


def test_on_the_nominal_without_perturbation_the_error_stays_zero(short_nominal):
    nom = short_nominal
    closed = tracking.simulate_gains(nom, tracking.task3_gains(nom), np.zeros(4))
    assert tracking.metrics(nom, closed).max_error < 1e-10


def test_metrics_against_a_hand_made_error():
    N = 2001
    t = np.arange(N) * 0.005
    x_opt = np.zeros((N, 4))
    nom = tracking.Nominal.__new__(tracking.Nominal)
    nom.t, nom.x, nom.u, nom.dt = t, x_opt, np.zeros(N - 1), 0.005
    x = x_opt.copy()
    x[:, 0] = np.exp(-t)  # |e| = exp(-t): 2 % of the maximum at t = ln 50
    closed = tracking.Closed(x, np.linspace(-2, 3, N - 1), None, None)
    m = tracking.metrics(nom, closed, u_min=-1.5, u_max=2.0)
    assert m.max_error == 1.0 and m.final_error == pytest.approx(np.exp(-10.0))
    assert m.last_window_error == pytest.approx(np.exp(-5.0), rel=1e-3)
    assert m.settling_time == pytest.approx(np.log(50), abs=0.006)
    assert m.bound_violation == pytest.approx(1.0)
    assert not m.success


def test_perturbations():
    np.testing.assert_array_equal(tracking.perturbation("report", "task3"), [0.441, 0.055, 0.413, 0.123])
    np.testing.assert_array_equal(tracking.perturbation("report", "task4"), [0.286, 0.452, 0.402, 0.247])
    a, b = tracking.perturbation("random", "task3", 7), tracking.perturbation("random", "task3", 7)
    np.testing.assert_array_equal(a, b)
    assert np.all((0 <= a) & (a <= 0.5))
    trials = tracking.trial_perturbations(200, seed=1)
    assert trials.shape == (200, 4) and trials.min() >= 0 and trials.max() <= 0.5
    with pytest.raises(ValueError, match="perturbation must be four finite numbers"):
        tracking.perturbation([1.0, np.nan, 0, 0], "task3")


def test_torque_pulse_lasts_0_2_s(short_nominal):
    w = tracking.torque_pulse(short_nominal, start=1.0, duration=0.2, amplitude=3.0)
    assert w.shape == (short_nominal.T,) and w.max() == 3.0
    assert np.count_nonzero(w) == 40  # 0.2 s / 0.005 s


def test_default_bounds_scale_with_the_equilibrium_torque():
    assert tracking.default_bounds(1) == (-1.5, 15.0)
    lo, hi = tracking.default_bounds(2)
    _, (_, u_eq2) = equilibria(dynamics.PARAMETER_SETS[2])
    assert hi == pytest.approx(15.0 * u_eq2 / 14.715) and lo == pytest.approx(-1.5 * u_eq2 / 14.715)


def test_heavier_plant_leaves_a_steady_offset_under_tvlqr(short_nominal):
    nom = short_nominal
    K = tracking.task3_gains(nom)
    out = tracking.run_scenarios(nom, {"TV-LQR": lambda d, plant, w: tracking.simulate_gains(nom, K, d, plant, w)},
                                 pulse=True, mass_mismatch=0.1, log=lambda line: None)
    (pulse, heavy) = out.values()
    assert pulse.max_error > 0.01 and pulse.final_error < pulse.max_error
    assert heavy.final_error > 0.01  # proportional feedback cannot hold a heavier arm without offset
