"""The Kalman filter on the error dynamics, noise and mismatch, and the offset-free controllers."""

import numpy as np
import pytest

import dynamics
from conftest import T_SHORT, short_config
from flexlink.app import config, pipeline, runs
from flexlink.app import trials as trials_mod
from flexlink.loop import metrics as metrics_mod
from flexlink.loop import nominal as nominal_mod
from flexlink.solvers import estimator


def test_filter_gains_equal_a_dense_gaussian_conditioning():
    rng = np.random.default_rng(5)
    T, nz, m = 7, 5, 2
    A = np.eye(4) + 0.1 * rng.normal(size=(T, 4, 4))
    B = 0.1 * rng.normal(size=(T, 4, 1))
    C = np.eye(4)[:2]
    L = rng.normal(size=(nz, nz))
    W = 0.01 * (L @ L.T + np.eye(nz))
    V = np.diag([0.02, 0.03])
    P0 = np.diag([0.3, 0.2, 0.5, 0.4, 1.0])
    gains = estimator.kalman_gains(A, B, C, W, V, P0, disturbance=True)
    # the joint Gaussian of z_0..z_{T-1} and y_0..y_{T-1}, written out densely
    Az = np.zeros((T, nz, nz))
    Az[:, :4, :4], Az[:, :4, 4], Az[:, 4, 4] = A, B[:, :, 0], 1.0
    Cz = np.hstack([C, np.zeros((m, 1))])
    # z_t = Phi_t z_0 + sum_s Phi_{t,s+1} w_s: stack the linear map from (z_0, w_0..w_{T-2})
    n_in = nz * T
    maps = [np.zeros((nz, n_in)) for _ in range(T)]
    maps[0][:, :nz] = np.eye(nz)
    for t in range(1, T):
        maps[t] = Az[t - 1] @ maps[t - 1]
        maps[t][:, nz * t : nz * (t + 1)] += np.eye(nz)
    cov_in = np.zeros((n_in, n_in))
    cov_in[:nz, :nz] = P0
    for t in range(1, T):
        cov_in[nz * t : nz * (t + 1), nz * t : nz * (t + 1)] = W
    for t in range(T):
        Z = maps[t] @ cov_in @ maps[t].T  # prior covariance of z_t
        if t == 0:
            prior = Z
        else:
            Y = np.vstack([Cz @ maps[s] for s in range(t)])  # y_0..y_{t-1} without their noise
            Syy = Y @ cov_in @ Y.T + np.kron(np.eye(t), V)
            Szy = maps[t] @ cov_in @ Y.T
            prior = Z - Szy @ np.linalg.solve(Syy, Szy.T)
        np.testing.assert_allclose(gains.P_prior[t], prior, rtol=1e-9, atol=1e-12, err_msg=f"Wrong P at step {t}")
        gain = prior @ Cz.T @ np.linalg.inv(Cz @ prior @ Cz.T + V)
        np.testing.assert_allclose(gains.L[t], gain, rtol=1e-9, atol=1e-12, err_msg=f"Wrong L at step {t}")


def test_the_disturbance_is_observable_from_the_angles():
    p = dynamics.PARAMETER_SETS[1]
    from equilibrium import equilibria

    _, (x_eq2, u_eq2) = equilibria(p)
    A, B = dynamics.jacobians(x_eq2, u_eq2, p)
    C = estimator.output_matrix("positions")
    assert estimator.observability_rank(A, B, C, disturbance=False) == 4
    assert estimator.observability_rank(A, B, C, disturbance=True) == 5


@pytest.mark.vm_slow
@pytest.mark.parametrize("task", ["task3", "task4"])
def test_without_noise_the_estimator_is_exact_and_changes_no_torque(short_nominal, task):
    nom = short_nominal
    plain = short_config()
    filtered = short_config(("tracking.estimator", "on"))
    run = getattr(runs, f"run_{task}")
    a, b = run(plain, nom), run(filtered, nom)
    e = b.closed.x[:-1] - nom.x[:-1]
    assert np.abs(b.closed.e_hat - e).max() < 1e-9
    np.testing.assert_allclose(b.closed.u, a.closed.u, atol=1e-9)
    np.testing.assert_allclose(b.closed.x, a.closed.x, atol=1e-9)


def test_angles_only_without_noise_the_estimate_converges(short_nominal):
    run = runs.run_task3(short_config(("tracking.measure", "positions")), short_nominal)
    e = run.closed.x[:-1] - short_nominal.x[:-1]
    miss = np.abs(run.closed.e_hat - e).max(axis=1)
    assert miss[0] > 0.1  # the velocities of the perturbation are unknown at first
    assert miss[len(miss) // 2 :].max() < 1e-9
    full = runs.run_task3(short_config(), short_nominal)
    assert run.metrics.last_window_error <= 1.01 * full.metrics.last_window_error


@pytest.fixture(scope="module")
def full_nominal(tmp_path_factory):
    """Task 2's optimum on the report's 30.5 s (its torque stays within the MPC's bounds, unlike the 10 s one)."""
    return pipeline.ensure_nominal(config.DEFAULT, tmp_path_factory.mktemp("full"), log=lambda line: None)


@pytest.mark.vm_slow
@pytest.mark.parametrize("task", ["task3", "task4"])
def test_offset_free_removes_a_constant_torque_disturbance_and_the_plain_controller_does_not(full_nominal, task):
    nom = full_nominal
    lin = nominal_mod.linearize(nom)
    w = np.full(nom.steps, 0.8)  # the plant gets 0.8 N m more than commanded (the bounds can still hold it)
    finals = {}
    for offset_free in (False, True):
        cfg = config.build([("tracking.offset_free", offset_free, "test")])
        items = trials_mod.controllers(cfg, task, nom, lin)
        name, _, sim, bounds, _ = items[-1]
        closed = sim(nom.x[0], w)
        m = metrics_mod.metrics(nom, closed, *bounds)
        finals[offset_free] = m
        if offset_free:
            assert closed.d_hat[-1] == pytest.approx(0.8, abs=1e-3)  # it found the disturbance
    assert finals[False].last_window_error > 1e-2
    assert finals[True].last_window_error < 1e-3
    if task == "task4":
        assert finals[True].bound_violation == 0.0


@pytest.mark.vm_slow
def test_mpc_bounds_apply_to_the_commanded_torque(short_nominal):
    cfg = short_config(("tracking.offset_free", True), ("mpc.u_max", 15.0))
    nom = short_nominal
    items = trials_mod.controllers(cfg, "task4", nom, nominal_mod.linearize(nom))
    _, _, sim, (u_min, u_max), _ = items[-1]
    closed = sim(nom.x[0], np.full(nom.steps, -1.0))
    assert closed.u_cmd.max() <= u_max + 1e-12 and closed.u_cmd.min() >= u_min - 1e-12
    np.testing.assert_allclose(closed.u, closed.u_cmd - 1.0)  # the plant got the commanded torque minus 1 N m


@pytest.mark.vm_slow
def test_real_conditions_keep_every_trial_bounded(short_nominal):
    cfg = config.build([("task2.T", T_SHORT, "t"), ("tracking.trials", 6, "t")] +
                       [(p, v, "t") for p, v in (("tracking.measure", "positions"), ("tracking.noise", (1e-3,)),
                                                 ("tracking.torque_noise", 0.05), ("tracking.mass_mismatch", 0.05),
                                                 ("mpc.u_max", 17.0), ("tracking.offset_free", True))])
    items = trials_mod.controllers(cfg, "task4", short_nominal, nominal_mod.linearize(short_nominal))
    for summary in trials_mod.trials(cfg, short_nominal, items, log=lambda line: None, jobs=1):
        assert summary.diverged == 0 and summary.estimator_rms < 0.05
        assert np.isnan(summary.max_bound_violation) or summary.max_bound_violation == 0.0


def test_the_filters_estimates_equal_a_dense_gaussian_conditioning(short_nominal):
    """The estimates (not only the gains) of the filter along the nominal, with measurements near it (where
    the non-linear prediction is the linear one to second order): the posterior means of the error and the
    disturbance given y_1..y_t, by a dense conditioning of the joint Gaussian."""
    T, nz, m = 8, 5, 2
    nom = short_nominal.head(T)  # T steps: a gain for each of the T measurements
    lin = nominal_mod.linearize(nom)
    C = estimator.output_matrix("positions")
    W = np.diag([1e-4, 1e-4, 1e-2, 1e-2, 1e-3]) ** 2
    V = np.diag([2e-3, 3e-3]) ** 2
    P0 = np.diag([1e-3, 1e-3, 0.5, 0.5, 1.0]) ** 2
    gains = estimator.kalman_gains(lin.A, lin.B, C, W, V, P0, disturbance=True)
    rng = np.random.default_rng(11)
    y = nom.x[:T] @ C.T + 1e-6 * rng.normal(size=(T, m))
    filt = estimator.Estimator(nom.model, nom.x, gains).start(y[0][None])
    estimates = [filt.z[0].copy()]
    for t in range(T - 1):
        filt.predict(t, np.array([nom.u[t]]))
        filt.correct(t + 1, y[t + 1][None])
        estimates.append(filt.z[0].copy())
    # dense, from step 1 (the first estimate is y_0 itself, and P_prior[1] is checked against a dense
    # conditioning above): z_t = Phi_t (z_1, w_1..w_{t-1}), z_1 ~ N(A_0 z_hat_0, P_prior[1]),
    # y_t - C x_opt_t = Cz z_t + v_t
    Az = np.zeros((T - 1, nz, nz))
    Az[:, :4, :4], Az[:, :4, 4], Az[:, 4, 4] = lin.A[: T - 1], lin.B[: T - 1, :, 0], 1.0
    Cz = np.hstack([C, np.zeros((m, 1))])
    n_in = nz * (T - 1)
    maps = [None, np.eye(nz, n_in)]
    for t in range(2, T):
        maps.append(Az[t - 1] @ maps[t - 1])
        maps[t][:, nz * (t - 1) : nz * t] += np.eye(nz)
    cov = np.zeros((n_in, n_in))
    cov[:nz, :nz] = gains.P_prior[1]
    for t in range(2, T):
        cov[nz * (t - 1) : nz * t, nz * (t - 1) : nz * t] = W
    mean_in = np.zeros(n_in)
    mean_in[:nz] = Az[0] @ estimates[0]
    Vf = V + estimator.VARIANCE_FLOOR * np.eye(m)
    for t in range(1, T):
        Y = np.vstack([Cz @ maps[s] for s in range(1, t + 1)])
        innovation = (y[1 : t + 1] - nom.x[1 : t + 1] @ C.T).ravel() - Y @ mean_in
        Syy = Y @ cov @ Y.T + np.kron(np.eye(t), Vf)
        posterior = maps[t] @ mean_in + maps[t] @ cov @ Y.T @ np.linalg.solve(Syy, innovation)
        np.testing.assert_allclose(estimates[t], posterior, rtol=0, atol=1e-10 + 1e-4 * np.abs(posterior).max(),
                                   err_msg=f"Wrong estimate at step {t}")
    assert np.abs(estimates[-1][:2]).max() > 1e-8  # the measurements moved the estimate: the check has teeth
