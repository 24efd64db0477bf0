"""Tracking pieces of Tasks 3 and 4: closed loops, metrics, statuses, perturbations, scenarios."""

import math

import numpy as np
import pytest

import dynamics
from equilibrium import equilibria
from flexlink.app import config, runs
from flexlink.app import trials as trials_mod
from flexlink.base.errors import InputError
from flexlink.loop import metrics as metrics_mod
from flexlink.loop import nominal as nominal_mod
from flexlink.loop import simulate as simulate_mod


def task3_gains(nom):
    Q, R, QT = config.DEFAULT.tracking.matrices()
    return nominal_mod.tvlqr(nominal_mod.linearize(nom), Q, R, QT).K


def test_tvlqr_closed_loop_from_a_perturbation_converges(short_nominal):
    nom = short_nominal
    K = task3_gains(nom)
    closed = simulate_mod.simulate_gains(nom, K, nom.x[0] + np.array([0.3, 0.2, 0.3, 0.2]))
    m = metrics_mod.metrics(nom, closed)
    e = metrics_mod.error_norms(nom, closed)
    assert m.final_error < 0.02 * m.max_error and m.status != "diverged"
    assert e[-200:].max() < 0.1 * e[:200].max()
    # the commanded torque is the TV-LQR law
    np.testing.assert_allclose(closed.u, nom.u + np.einsum("ti,ti->t", K[:, 0], closed.x[:-1] - nom.x[:-1]))


def test_gain_simulation_equals_step_by_step_simulation(short_nominal):
    nom = short_nominal
    K = task3_gains(nom)
    x0 = nom.x[0] + np.array([0.2, -0.1, 0.0, 0.3])
    fast = simulate_mod.simulate_gains(nom, K, x0)
    slow = simulate_mod.simulate(nom, simulate_mod.GainController(nom.u, K), x0)
    np.testing.assert_allclose(fast.x, slow.x, atol=1e-12)
    batch = simulate_mod.simulate(nom, simulate_mod.GainController(nom.u, K), np.stack([x0, nom.x[0]]))
    np.testing.assert_allclose(batch.x[0], slow.x, atol=1e-12)


def test_on_the_nominal_without_perturbation_the_error_stays_zero(short_nominal):
    nom = short_nominal
    closed = simulate_mod.simulate_gains(nom, task3_gains(nom), nom.x[0])
    assert metrics_mod.metrics(nom, closed).max_error < 1e-10


def hand_made(e_of_t, u=None, N=2001, dt=0.005):
    t = np.arange(N) * dt
    nom = nominal_mod.Nominal(t=t, x=np.zeros((N, 4)), u=np.zeros(N - 1), params=dynamics.PARAMETER_SETS[1], dt=dt)
    x = np.zeros((N, 4))
    x[:, 0] = e_of_t(t)
    u = np.zeros(N - 1) if u is None else u
    return nom, simulate_mod.Closed(x, u, np.zeros(N - 1), np.zeros(N - 1, dtype=int), np.array(-1))


def test_metrics_against_a_hand_made_error():
    nom, closed = hand_made(lambda t: np.exp(-t), u=np.linspace(-2, 3, 2000))  # 2 % of the maximum at ln 50
    m = metrics_mod.metrics(nom, closed, u_min=-1.5, u_max=2.0)
    assert m.max_error == 1.0 and m.final_error == pytest.approx(np.exp(-10.0))
    assert m.last_window_error == pytest.approx(np.exp(-5.0), rel=1e-3)
    assert m.bound_violation == pytest.approx(1.0)
    assert m.status == "not_settled" and math.isnan(m.settling_time)
    assert "not settled" in m.line() and "inf" not in m.line()
    settled = metrics_mod.metrics(nom, closed, settle_tol=0.01)
    assert settled.status == "settled" and settled.settling_time == pytest.approx(np.log(50), abs=0.006)
    assert math.isnan(settled.bound_violation) and "bound" not in settled.line()  # no bounds, no violation


def test_a_loop_that_never_comes_back_is_lost_and_a_slow_one_is_not_settled():
    cases = [  # (e(t), status): e_0 = 1; lost when the last 5 s and the end are at least half of it
        (lambda t: np.where(t < 1, 1.0, 0.6), "lost"),  # came to rest elsewhere
        (lambda t: 1.0 + 0.5 * np.sin(3 * t), "lost"),  # keeps moving
        (lambda t: np.where(t < 1, 1.0, 0.4), "not_settled"),  # an offset below half the initial error
        (lambda t: np.exp(-t / 4), "not_settled"),  # comes back slowly: 0.29 at 5 s, 0.08 at 10 s
        (lambda t: np.where(t < 9.9, 1.0, 0.2), "not_settled"),  # still coming back at the end
        (lambda t: np.exp(-2 * t), "settled"),
    ]
    for e_of_t, status in cases:
        m = metrics_mod.metrics(*hand_made(e_of_t))
        assert m.status == status, (status, m)
        assert m.initial_error == 1.0
    lost = metrics_mod.metrics(*hand_made(lambda t: np.where(t < 1, 1.0, 0.6)))
    assert lost.lost_text() == "the error over the last 5 s (0.6) is not below half the initial error (1)"
    assert "lost" in lost.line() and math.isnan(lost.settling_time)
    # no initial error to come back from (a scenario from x_opt(0)), or no time to: judged by the tolerance alone
    assert metrics_mod.metrics(*hand_made(lambda t: np.where(t > 1, 0.5, 0.0))).status == "not_settled"
    assert metrics_mod.metrics(*hand_made(lambda t: np.where(t < 1, 1.0, 0.6), N=801)).status == "not_settled"
    assert metrics_mod.STATUSES == ("settled", "not_settled", "lost", "diverged")


def test_divergence_is_detected_past_the_bound_and_stops_the_loop(short_nominal):
    nom = short_nominal
    K = task3_gains(nom)
    closed = simulate_mod.simulate_gains(nom, K, nom.x[0] + np.array([1e6, 0.0, 0.0, 0.0]))
    m = metrics_mod.metrics(nom, closed)
    assert m.status == "diverged" and "DIVERGED" in m.line() and "inf" not in m.line()
    spin = simulate_mod.simulate(nom, lambda t, dx, shift: (200.0, 0), nom.x[0] + np.array([3.0, 0, 0, 0]))  # spins
    e = metrics_mod.error_norms(nom, spin)
    k = int(spin.diverged_at)
    bound = metrics_mod.divergence_bound(3.0)
    assert bound == pytest.approx(30.0) and 0 < k < nom.steps
    assert e[k] > bound and np.all(e[:k] <= bound)
    assert np.all(np.isnan(spin.x[k + 1 :]))
    assert metrics_mod.metrics(nom, spin).status == "diverged"


def test_divergence_bound_is_ten_times_the_initial_error_and_at_least_pi():
    assert metrics_mod.divergence_bound(0.0) == math.pi
    assert metrics_mod.divergence_bound(1.0) == 10.0


def test_perturbations():
    cfg = config.DEFAULT
    np.testing.assert_array_equal(cfg.tracking.delta("task3"), [0.441, 0.055, 0.413, 0.123])
    np.testing.assert_array_equal(cfg.tracking.delta("task4"), [0.286, 0.452, 0.402, 0.247])
    random = config.build([("tracking.perturbation", "random", "t"), ("tracking.seed", 7, "t")])
    a, b = random.tracking.delta("task3"), random.tracking.delta("task4")
    np.testing.assert_array_equal(a, b)
    assert np.all((0 <= a) & (a <= 0.5))
    trials = simulate_mod.trial_perturbations(200, seed=1, high=0.5)
    assert trials.shape == (200, 4) and trials.min() >= 0 and trials.max() <= 0.5
    with pytest.raises(InputError, match="perturbation must be 4 numbers"):
        config.build([("tracking.perturbation", (1.0, 2.0), "--perturbation")])


def test_torque_pulse_lasts_0_2_s(short_nominal):
    w = simulate_mod.torque_pulse(short_nominal, start=1.0, duration=0.2, amplitude=3.0)
    assert w.shape == (short_nominal.steps,) and w.max() == 3.0
    assert np.count_nonzero(w) == 40  # 0.2 s / 0.005 s


def test_default_bounds_scale_with_the_equilibrium_torque():
    assert config.DEFAULT.torque_bounds() == (-1.5, 15.0)
    lo, hi = config.build([("set", 2, "t")]).torque_bounds()
    _, (_, u_eq2) = equilibria(dynamics.PARAMETER_SETS[2])
    assert hi == pytest.approx(15.0 * u_eq2 / 14.715) and lo == pytest.approx(-1.5 * u_eq2 / 14.715)
    with pytest.raises(InputError, match=r"u_min must be below u_max, got 20 >= 15 \(the default u_max"):
        config.build([("mpc.u_min", 20.0, "t")])


def test_bounds_that_cannot_hold_the_nominal_are_named(short_nominal):
    nom = short_nominal
    assert nominal_mod.bounds_warning(nom, -1.5, 16.0, 14.715) is None  # this 10 s optimum peaks at 15.01 N m
    line = nominal_mod.bounds_warning(nom, -1.5, 5.0, 14.715)
    k = int(np.flatnonzero(nom.u > 5.0)[0])
    assert line.startswith("warning: the nominal torque leaves [-1.5, 5] N m at step")
    assert f"step {k} " in line and f"{nom.u[k]:.4g} N m" in line and "\n" not in line and len(line) <= 100


def test_pulse_scenario_starts_from_the_nominal_and_recovers(short_nominal):
    nom = short_nominal
    cfg = config.build([("task2.T", 10.0, "t"), ("tracking.pulse", True, "t")])
    items = trials_mod.controllers(cfg, "task3", nom, nominal_mod.linearize(nom))
    pulse = trials_mod.pulse_scenario(cfg, nom, items, log=lambda line: None)
    (run,) = pulse.runs
    closed, m = run.closed, run.metrics
    assert np.all(closed.x[0] == nom.x[0])  # no initial perturbation
    start = cfg.task2.transition[0]
    assert metrics_mod.error_norms(nom, closed)[nom.t <= start].max() < 1e-12  # nothing happens before the pulse
    assert m.max_error > 0.01 and m.final_error < 0.1 * m.max_error


def test_heavier_plant_leaves_a_steady_offset_under_tvlqr(short_nominal):
    nom = short_nominal
    cfg = config.build([("task2.T", 10.0, "t"), ("tracking.mass_mismatch", 0.1, "t")])
    run = runs.run_task3(cfg, nom)
    assert run.metrics.final_error > 0.01  # proportional feedback cannot hold a heavier arm without offset
    heavier = dynamics.PARAMETER_SETS[1].scaled_masses(1.1)
    np.testing.assert_allclose(dynamics.step(run.closed.x[:-1], run.closed.u, heavier), run.closed.x[1:],
                               atol=1e-12)  # the loop ran on the heavier plant


def test_compiled_gain_loop_reports_the_commanded_torque_like_the_stepped_loop(short_nominal):
    nom = short_nominal
    K = task3_gains(nom)
    w = simulate_mod.torque_pulse(nom, start=1.0, duration=0.2, amplitude=3.0)
    x0 = nom.x[0] + np.array([0.1, 0.0, 0.1, 0.0])
    fast = simulate_mod.simulate_gains(nom, K, x0, disturbance=w)
    stepped = simulate_mod.simulate(nom, simulate_mod.GainController(nom.u, K), x0, disturbance=w)
    np.testing.assert_allclose(fast.u_cmd, stepped.u_cmd, atol=1e-9)
    np.testing.assert_allclose(fast.u, stepped.u, atol=1e-9)
    np.testing.assert_allclose(fast.u - fast.commanded, w, atol=1e-12)  # the plant's torque adds the pulse


def test_a_bound_is_active_where_the_commanded_torque_is_on_it_whatever_the_plant_adds():
    u_cmd = np.array([0.0, 15.0, 15.0, -1.5, 3.0])
    noise = np.array([0.01, -0.02, 0.03, 0.01, 0.0])
    closed = simulate_mod.Closed(np.zeros((6, 4)), u_cmd + noise, np.zeros(5), np.zeros(5, dtype=int),
                             np.array(-1), u_cmd)
    assert closed.bound_active(-1.5, 15.0).tolist() == [False, True, True, True, False]
    plain = closed._replace(u_cmd=None)  # without a separate command, the applied torque is the command
    assert plain.bound_active(-1.5, 15.0).tolist() == [False] * 5


def test_the_clipped_tvlqr_is_the_tvlqr_law_saturated_at_each_step(short_nominal):
    """Task 4's clipped baseline: from its own states, every commanded torque is clip(u_opt + K dx, bounds); its
    bound is active where the unbounded law would leave the bounds, and the two loops differ only after that."""
    nom = short_nominal
    cfg = config.build([("task2.T", 10.0, "test")])
    lin = nominal_mod.linearize(nom)
    run = runs.run_task4(cfg, nom, lin)
    lo, hi = run.bounds
    clipped, free = run.clipped, run.comparison
    law = nom.u + np.einsum("ti,ti->t", run.K[:, 0], clipped.x[:-1] - nom.x[:-1])  # the TV-LQR law, its own states
    np.testing.assert_allclose(clipped.commanded, np.clip(law, lo, hi), rtol=0, atol=1e-12)
    assert np.count_nonzero(clipped.bound_active(lo, hi)) >= 5 and law.min() < lo - 0.5  # the clip mattered
    first = int(np.argmax((free.commanded < lo) | (free.commanded > hi)))
    np.testing.assert_allclose(clipped.x[: first + 1], free.x[: first + 1], rtol=0, atol=1e-12)
    assert np.abs(clipped.x[first + 2] - free.x[first + 2]).max() > 1e-6
    assert run.clipped_metrics.bound_violation == 0 and run.comparison_metrics.bound_violation > 0.5
    trial = trials_mod.controllers(cfg, "task4", nom, lin)[-1]
    assert trial.name == trials_mod.CLIPPED and trial.bounds == (lo, hi)
    np.testing.assert_allclose(trial.simulate(nom.x[0] + cfg.tracking.delta("task4")).x, clipped.x, atol=1e-12)


def test_the_noise_aware_criterion_is_the_filters_predicted_rms_and_a_loop_can_fail_it(full_nominal):
    """Angles measured with noise and a heavier plant: with the offset-free filter every trial tracks within
    twice the RMS that the filter's covariance predicts; without it the offset keeps every trial above."""
    nom = full_nominal
    lin = nominal_mod.linearize(nom)
    settings = [("tracking.trials", 2), ("tracking.measure", "positions"),
                ("tracking.noise", (1e-3,)), ("tracking.mass_mismatch", 0.05), ("mpc.u_max", 17.0)]
    rates = {}
    for offset_free in (True, False):
        cfg = config.build([(p, v, "test") for p, v in settings + [("tracking.offset_free", offset_free)]])
        bar = runs.predicted_rms(cfg, nom, lin)
        gains = runs.sensing_of(cfg, nom, lin).gains
        window = nom.t[:-1] >= nom.t[-1] - cfg.tracking.settle_window
        assert bar == pytest.approx(np.sqrt(np.mean([np.trace(P[:4, :4]) for P in gains.P_post[window]])))
        assert 1e-4 < bar < 1e-2  # of the order of the angles' noise, 1e-3 rad
        tvlqr = trials_mod.controllers(cfg, "task4", nom, lin)[:1]
        (summary,) = trials_mod.trials(cfg, nom, tvlqr, lambda line: None, 1)
        assert summary.noise_bar == bar
        rates[offset_free] = summary.noise_success_rate
        worst = summary.rms_last_window / bar
        assert (worst <= trials_mod.NOISE_FACTOR) == (summary.noise_success_rate == 1.0)
    assert rates == {True: 1.0, False: 0.0}, rates
    assert math.isnan(runs.predicted_rms(config.DEFAULT, nom, lin))  # no noise, no criterion
