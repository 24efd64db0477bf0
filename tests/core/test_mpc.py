"""The LTV MPC against the finite-horizon LQR, a second QP solver and a stage-wise QP."""

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from flexlink.app import runs
from flexlink.loop import metrics as metrics_mod
from flexlink.loop import nominal as nominal_mod
from flexlink.loop import simulate as simulate_mod
from ltv_solver_LQR import dare, solve_lqr
from reference import mpc_decision, solve_condensed_qp
from solver_MPC import (
    LTVMPC,
    PATH_QP,
    PATH_UNCONSTRAINED,
    STATUS_OK,
    STATUS_SOLVER,
    condense,
)

Q = np.diag([200.0, 200.0, 1.0, 1.0])
R = 0.1
H = 25


def random_ltv(T=60, seed=0):
    rng = np.random.default_rng(seed)
    A = np.eye(4) + 0.05 * rng.normal(size=(T, 4, 4))
    B = 0.05 * rng.normal(size=(T, 4, 1))
    A_pad = np.eye(4) + 0.05 * rng.normal(size=(4, 4))
    B_pad = 0.05 * rng.normal(size=(4, 1))
    return A, B, rng.uniform(0, 5, T), A_pad, B_pad, 2.0


def make_mpc(A, B, u_nom, A_pad, B_pad, u_pad, u_min=-1e6, u_max=1e6, **kw):
    K = np.zeros((A.shape[0], 1, 4))
    return LTVMPC(A, B, u_nom, Q, R, H, u_min, u_max, A_pad, B_pad, u_pad, K, **kw)


def padded(A, B, A_pad, B_pad, t):
    """The window's matrices A_{t..t+H-1}, with the padding past the end."""
    A_ext = np.concatenate([A, np.repeat(A_pad[None], H, axis=0)])
    B_ext = np.concatenate([B, np.repeat(B_pad[None], H, axis=0)])
    return A_ext[t : t + H], B_ext[t : t + H]


@pytest.mark.parametrize("terminal", ["Q", "dare"])
@pytest.mark.parametrize("t", [0, 17, 40, 59])
def test_unconstrained_first_correction_equals_finite_horizon_lqr(t, terminal):
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    mpc = make_mpc(A, B, u_nom, A_pad, B_pad, u_pad, terminal=terminal)
    QT = Q if terminal == "Q" else dare(A_pad, B_pad, Q, [[R]])[0]
    dx = np.array([0.3, -0.2, 0.5, 0.1])
    Aw, Bw = padded(A, B, A_pad, B_pad, t)
    K0 = solve_lqr(Aw, Bw, Q, [[R]], QT).K[0]
    dU, status, path = mpc_decision(mpc, t, dx)
    assert status == STATUS_OK and path == PATH_UNCONSTRAINED
    assert dU[0] == pytest.approx((K0 @ dx)[0], abs=1e-8)
    u, status = mpc(t, dx)
    assert u == pytest.approx(u_nom[t] + (K0 @ dx)[0], abs=1e-8)
    qp, status = mpc.solve_qp(t, dx)  # the QP solver agrees with the unconstrained minimizer
    assert status == STATUS_OK
    np.testing.assert_allclose(qp, dU, atol=1e-9)


@pytest.mark.parametrize("t", [0, 20, 35, 59])
def test_cost_to_go_terminal_makes_the_first_move_the_tvlqr_with_the_same_weights(t):
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    mpc = make_mpc(A, B, u_nom, A_pad, B_pad, u_pad)  # terminal="cost-to-go" is the default
    assert mpc.terminal == "cost-to-go"
    P_end = scipy.linalg.solve_discrete_are(A_pad, B_pad, Q, [[R]])  # independent of the project's dare
    K = solve_lqr(A, B, Q, [[R]], P_end).K  # TV-LQR over the whole trajectory, cost-to-go P_end at its end
    np.testing.assert_allclose(mpc.G[t, 0], K[t, 0], rtol=1e-10, atol=1e-10 * np.abs(K[t]).max())
    dx = np.array([0.3, -0.2, 0.5, 0.1])
    u, status = mpc(t, dx)
    assert status == STATUS_OK and u == pytest.approx(u_nom[t] + K[t, 0] @ dx, abs=1e-10)


def test_condensed_cost_equals_the_simulated_cost():
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    qp = condense(A, B, u_nom, Q, R, 3 * Q, H, -1.0, 1.0, A_pad, B_pad, u_pad, gains=True)
    rng = np.random.default_rng(4)
    t, dx0 = 50, rng.normal(size=4)
    Aw, Bw = padded(A, B, A_pad, B_pad, t)

    def simulated(dU):
        dx, J = dx0, 0.0
        for i in range(H):
            J += 0.5 * (dx @ Q @ dx + R * dU[i] ** 2)
            dx = Aw[i] @ dx + Bw[i, :, 0] * dU[i]
        return J + 0.5 * dx @ (3 * Q) @ dx

    c0 = simulated(np.zeros(H))
    for _ in range(3):
        dU = rng.normal(size=H)
        model = 0.5 * dU @ qp.Hq[t] @ dU + (qp.F[t] @ dx0) @ dU + c0
        assert model == pytest.approx(simulated(dU), rel=1e-12)
    # bounds of the window: u_min - u_opt, padded with the final torque
    np.testing.assert_allclose(qp.lb[50], -1.0 - np.r_[u_nom[50:], np.full(15, u_pad)])


def stagewise_qp(Aw, Bw, dx0, lb, ub, QT):
    """The same window problem, not condensed: states and inputs as variables, solved by qpOASES."""
    opti = ca.Opti("conic")
    X = opti.variable(4, H + 1)
    U = opti.variable(1, H)
    J = 0
    for i in range(H):
        J += 0.5 * (ca.bilin(Q, X[:, i], X[:, i]) + R * U[i] ** 2)
        opti.subject_to(X[:, i + 1] == Aw[i] @ X[:, i] + Bw[i] @ U[i])
    J += 0.5 * ca.bilin(QT, X[:, H], X[:, H])
    opti.subject_to(X[:, 0] == dx0)
    opti.subject_to(opti.bounded(lb, U.T, ub))
    opti.minimize(J)
    opti.solver("qpoases", {"printLevel": "none"})
    return np.asarray(opti.solve().value(U)).ravel()


@pytest.mark.parametrize("t", [3, 45])
def test_active_bounds_are_respected_and_match_second_solvers(t):
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    u_min, u_max = 0.5, 4.0
    mpc = make_mpc(A, B, u_nom, A_pad, B_pad, u_pad, u_min=u_min, u_max=u_max, terminal="Q")
    dx = np.array([3.0, -2.0, 4.0, 1.0])
    dU, status, path = mpc_decision(mpc, t, dx)
    assert status == STATUS_OK and path == PATH_QP
    lb, ub = mpc.lb[t], mpc.ub[t]
    active = (dU <= lb + 1e-9) | (dU >= ub - 1e-9)
    assert active.sum() >= 3, "the test needs active bounds"
    assert np.all(dU >= lb - 1e-12) and np.all(dU <= ub + 1e-12)
    for solver in ("qpoases", "osqp"):
        x, ok = solve_condensed_qp(mpc.window(t)[0], mpc.window(t)[1] @ dx, lb, ub, solver)
        assert ok
        np.testing.assert_allclose(dU, x, atol=1e-6, err_msg=f"daqp and {solver} disagree")
    Aw, Bw = padded(A, B, A_pad, B_pad, t)
    np.testing.assert_allclose(dU, stagewise_qp(Aw, Bw, dx, lb, ub, Q), atol=1e-6)
    u, _ = mpc(t, dx)
    assert u_min <= u <= u_max


def test_solver_failure_falls_back_to_clipped_tvlqr():
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    K = np.tile([[[-2.0, 1.0, -0.5, 0.3]]], (A.shape[0], 1, 1))
    mpc = LTVMPC(A, B, u_nom, Q, R, H, 0.5, 4.0, A_pad, B_pad, u_pad, K, solver="daqp",
                 solver_options={"daqp": {"iter_limit": 1}})  # far too few iterations: the QP fails
    dx = np.array([3.0, -2.0, 4.0, 1.0])
    u, status = mpc(10, dx)
    assert status == STATUS_SOLVER and mpc.fallbacks == 1
    assert u == pytest.approx(np.clip(u_nom[10] + K[10, 0] @ dx, 0.5, 4.0))
    u, status = mpc(11, np.zeros(4))  # the unconstrained optimum at dx = 0 is du = 0: one iteration may do
    assert mpc.fallbacks == 1 + (status != STATUS_OK)


def test_riccati_passes_that_do_not_settle_fall_back_to_clipped_tvlqr(monkeypatch):
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    K = np.tile([[[-2.0, 1.0, -0.5, 0.3]]], (A.shape[0], 1, 1))
    mpc = LTVMPC(A, B, u_nom, Q, R, H, -6.0, 6.0, A_pad, B_pad, u_pad, K, solver="riccati")
    assert mpc.solver_name == "riccati"
    solve = mpc._box.solve
    monkeypatch.setattr(mpc._box, "solve", lambda lo, hi: solve(lo, hi)._replace(converged=False))
    dx = 10 * np.array([3.0, -2.0, 4.0, 1.0])
    assert np.any(np.abs(mpc.G[10] @ dx) > 6.0), "the test needs an active bound"
    u, status = mpc(10, dx)
    assert status == STATUS_SOLVER and mpc.fallbacks == 1
    assert u == pytest.approx(np.clip(u_nom[10] + K[10, 0] @ dx, -6.0, 6.0))
    us, statuses = mpc(10, np.stack([dx, np.zeros(4), dx]))  # a batch: the QP loops fall back, the other not
    assert list(statuses) == [STATUS_SOLVER, STATUS_OK, STATUS_SOLVER] and mpc.fallbacks == 3
    assert us[1] == pytest.approx(u_nom[10]) and us[2] == u


def test_mpc_closed_loop_converges_within_bounds(short_nominal):
    nom = short_nominal
    lin = nominal_mod.linearize(nom)
    K = nominal_mod.tvlqr(lin, Q, [[R]], Q).K
    mpc = LTVMPC(lin.A, lin.B, nom.u, Q, R, H, -1.5, 15.0, lin.A_end, lin.B_end, lin.u_end, K)
    closed = simulate_mod.simulate(nom, mpc, nom.x[0] + np.array([0.3, 0.2, 0.3, 0.2]))
    m = metrics_mod.metrics(nom, closed, -1.5, 15.0)
    assert m.bound_violation == 0.0 and mpc.fallbacks == 0 and m.status != "diverged"
    assert m.final_error < 0.05 * m.max_error
    assert np.all(closed.status == 0) and np.all(closed.step_time_s > 0)
    assert mpc.steps_unconstrained + mpc.steps_qp == nom.steps and mpc.steps_qp > 0


def test_fast_path_gives_the_qp_solvers_torques_on_every_step(short_nominal):
    nom = short_nominal
    lin = nominal_mod.linearize(nom)
    K = nominal_mod.tvlqr(lin, Q, [[R]], Q).K
    mpc = LTVMPC(lin.A, lin.B, nom.u, Q, R, H, -1.5, 15.0, lin.A_end, lin.B_end, lin.u_end, K)
    closed = simulate_mod.simulate(nom, mpc, nom.x[0] + np.array([0.3, 0.2, 0.3, 0.2]))
    dx = closed.x[:-1] - nom.x[:-1]
    for t in range(0, nom.steps, 7):  # the QP solver on the same errors, whichever path the loop took
        dU, status = mpc.solve_qp(t, dx[t])
        assert status == STATUS_OK
        u_qp = min(max(nom.u[t] + dU[0], -1.5), 15.0)
        assert closed.u[t] == pytest.approx(u_qp, abs=1e-12), f"step {t}"


@pytest.mark.vm_slow
def test_batch_of_loops_equals_the_loops_one_by_one(short_nominal):
    nom = short_nominal
    lin = nominal_mod.linearize(nom)
    K = nominal_mod.tvlqr(lin, Q, [[R]], Q).K
    mpc = LTVMPC(lin.A, lin.B, nom.u, Q, R, H, -1.5, 15.0, lin.A_end, lin.B_end, lin.u_end, K)
    deltas = simulate_mod.trial_perturbations(5, seed=3, high=0.5)
    batch = simulate_mod.simulate(nom, mpc, nom.x[0] + deltas)
    qp_batch = mpc.steps_qp
    mpc.reset()
    for i, d in enumerate(deltas):
        one = simulate_mod.simulate(nom, mpc, nom.x[0] + d)
        np.testing.assert_allclose(batch.x[i], one.x, atol=1e-12)
        np.testing.assert_allclose(batch.u[i], one.u, atol=1e-12)
    assert mpc.steps_qp == qp_batch > 0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(horizon=0), "horizon must be an integer >= 1, got 0"),
        (dict(u_min=2.0, u_max=1.0), "u_min must be below u_max"),
        (dict(terminal="P"), "terminal must be one of cost-to-go, Q, dare, got 'P'"),
        (dict(solver="gurobi"), "solver must be one of"),
        (dict(R=0.0), "R must be positive, got 0.0"),
    ],
)
def test_invalid_mpc_arguments_are_rejected(kwargs, message):
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv(T=10)
    args = dict(A=A, B=B, u_nom=u_nom, Q=Q, R=R, horizon=H, u_min=-1.0, u_max=1.0, A_pad=A_pad, B_pad=B_pad,
                u_pad=u_pad, fallback_K=np.zeros((10, 1, 4)))
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        LTVMPC(**args)


@pytest.fixture(scope="module")
def full_results(tmp_path_factory):
    return tmp_path_factory.mktemp("full")


@pytest.mark.vm_slow
@pytest.mark.parametrize("param_set", [1, 2, 3])
def test_cost_to_go_mpc_holds_the_bounds_and_matches_the_unconstrained_tvlqr(param_set, full_results):
    from flexlink.app import config, pipeline
    cfg = config.build([("set", param_set, "test")])
    nominal = pipeline.ensure_nominal(cfg, full_results, log=lambda line: None)
    run = runs.run_task4(cfg, nominal)
    m, m_lqr = run.metrics, run.comparison_metrics
    assert m.status != "diverged" and m.bound_violation == 0.0 and run.mpc.fallbacks == 0
    assert m.last_window_error <= 1.2 * m_lqr.last_window_error
    assert m.max_error <= 1.05 * m_lqr.max_error
    if param_set == 1:
        assert m.last_window_error < 1e-5 and m.status == "settled"
        assert m.settling_time == pytest.approx(m_lqr.settling_time, rel=0.1)
        assert m_lqr.bound_violation > 1.0  # the unconstrained TV-LQR would leave the bounds


@pytest.mark.vm_slow
def test_report_terminal_weight_q_leaves_the_set_1_mpc_slow(full_results):
    from flexlink.app import config, pipeline
    cfg = config.build([("mpc.terminal", "Q", "test")])
    nominal = pipeline.ensure_nominal(cfg, full_results, log=lambda line: None)
    run = runs.run_task4(cfg, nominal)
    assert run.metrics.status == "not_settled" and run.metrics.last_window_error > 1e-3


@pytest.mark.parametrize("terminal", ["cost-to-go", "Q", "dare"])
def test_window_lqr_gains_equal_the_condensed_minimizer(terminal):
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    mpc = make_mpc(A, B, u_nom, A_pad, B_pad, u_pad, terminal=terminal)
    full = condense(A, B, u_nom, Q, R, mpc.QT, H, -1e6, 1e6, A_pad, B_pad, u_pad, gains=True)
    np.testing.assert_allclose(mpc.G, full.G, rtol=1e-9, atol=1e-10 * np.abs(full.G).max())
    np.testing.assert_allclose(mpc.G, -np.linalg.solve(full.Hq, full.F), rtol=1e-9, atol=1e-10 * np.abs(full.G).max())
    np.testing.assert_allclose(mpc.window(37)[0], full.Hq[37], rtol=1e-12)
    np.testing.assert_allclose(mpc.window(59)[1], full.F[59], rtol=1e-12)  # built with 37's block


@pytest.mark.parametrize("terminal", ["cost-to-go", "dare"])
def test_a_given_cost_to_go_gives_the_terminal_weights_computed_without_it(short_nominal, terminal):
    nom = short_nominal
    lin = nominal_mod.linearize(nom)
    lqr = solve_lqr(lin.A, lin.B, Q, [[R]], dare(lin.A_end, lin.B_end, Q, [[R]])[0])
    args = (lin.A, lin.B, nom.u, Q, R, H, -1.5, 15.0, lin.A_end, lin.B_end, lin.u_end, lqr.K)
    given = LTVMPC(*args, terminal=terminal, cost_to_go=lqr.P)
    computed = LTVMPC(*args, terminal=terminal)
    np.testing.assert_allclose(given.QT, computed.QT, rtol=1e-12, atol=1e-12 * np.abs(computed.QT).max())
    np.testing.assert_allclose(given.G, computed.G, rtol=1e-12, atol=1e-12 * np.abs(computed.G).max())


@pytest.mark.parametrize("excess", [-0.3, -1e-3, 1e-3, 0.3, 0.9])
@pytest.mark.parametrize("batch", [False, True])
def test_the_fast_path_is_taken_exactly_when_the_unconstrained_window_is_feasible(excess, batch):
    """The window's unconstrained minimizer ``G dx`` (from the condensed QP, computed independently) is
    scaled to pass the nearest bound by ``excess`` N m: the QP runs exactly when the window leaves its
    bounds, and then its move is applied."""
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    mpc = make_mpc(A, B, u_nom, A_pad, B_pad, u_pad, u_min=-6.0, u_max=6.0, terminal="Q")
    qp = condense(A, B, u_nom, Q, R, Q, H, -6.0, 6.0, A_pad, B_pad, u_pad, gains=True)
    rng = np.random.default_rng(5)
    for t in (0, 20, 45):
        v = rng.normal(size=4)
        dU = qp.G[t] @ v
        room = np.where(dU > 0, qp.ub[t], qp.lb[t]) / dU  # the scale at which each move reaches its bound
        i = int(np.argmin(room))
        dx = (room[i] + excess / abs(dU[i])) * v
        window = qp.G[t] @ dx
        feasible = bool(np.all(window >= qp.lb[t]) and np.all(window <= qp.ub[t]))
        assert feasible == (excess < 0)  # the construction: the nearest bound is passed by the excess
        mpc.reset()
        u, status = mpc(t, dx[None]) if batch else mpc(t, dx)
        assert (mpc.steps_qp == 1) == (not feasible), (t, excess)
        if not feasible:
            x, ok = solve_condensed_qp(qp.Hq[t], qp.F[t] @ dx, qp.lb[t], qp.ub[t], "qpoases")
            assert ok and np.ravel(u)[0] == pytest.approx(u_nom[t] + x[0], abs=1e-6)
        else:
            assert np.ravel(u)[0] == pytest.approx(u_nom[t] + window[0], abs=1e-12)


def _qp_cases(mpc, t, n, seed=0):
    """``n`` errors whose window at step ``t`` has an active bound, and shifts of the bounds."""
    rng = np.random.default_rng(seed)
    dx = rng.uniform(-3.0, 3.0, (8 * n, 4))
    outside = [d for d in dx if not np.all((mpc.G[t] @ d >= mpc._lo[t]) & (mpc.G[t] @ d <= mpc._hi[t]))]
    assert len(outside) >= n
    return np.array(outside[:n]), rng.uniform(-0.2, 0.2, n)


@pytest.mark.parametrize("horizon", [5, 25, 60])
def test_the_riccati_passes_and_the_condensed_qp_solve_the_same_windows(horizon):
    A, B, u_nom, A_pad, B_pad, u_pad = random_ltv()
    K = np.zeros((A.shape[0], 1, 4))
    args = (A, B, u_nom, Q, R, horizon, 0.5, 4.5, A_pad, B_pad, u_pad, K)
    riccati, daqp = LTVMPC(*args, solver="riccati"), LTVMPC(*args, solver="daqp")
    for t, n in ((3, 1), (20, 7), (41, 12)):
        dx, shift = _qp_cases(riccati, t, n, seed=t)
        one, statuses = riccati.solve_qps(t, dx, shift)
        other, statuses_daqp = daqp.solve_qps(t, dx, shift)
        assert np.all(statuses == STATUS_OK) and np.all(statuses_daqp == STATUS_OK)
        np.testing.assert_allclose(one, other, rtol=0, atol=1e-9)
        assert np.any(np.isclose(one, riccati.lb[t] + shift[:, None], rtol=0, atol=1e-12)), "no bound active"


def test_loops_of_several_controllers_stepped_together_equal_each_alone(short_nominal):
    nom = short_nominal
    lin = nominal_mod.linearize(nom)
    K = nominal_mod.tvlqr(lin, Q, [[R]], Q).K
    mpcs = [LTVMPC(lin.A, lin.B, nom.u, Q, R, h, -1.5, 15.0, lin.A_end, lin.B_end, lin.u_end, K, terminal=term)
            for h, term in ((5, "dare"), (25, "cost-to-go"), (10, "Q"))]
    x0 = nom.x[0] + np.array([[0.1, 0.0, 0.0, 0.0], [0.4, 0.1, 0.3, 0.0], [0.2, -0.1, 0.0, 0.2]])
    w = np.zeros((3, nom.steps))
    w[0] = simulate_mod.torque_pulse(nom, 2.0, 1.0, 300.0)  # spins the first arm round: it diverges
    together = simulate_mod.simulate_bank(nom, mpcs, x0, disturbance=w)
    counts = [m.steps_qp for m in mpcs]
    for mpc, x, wi, loop, count in zip(mpcs, x0, w, together, counts):
        mpc.reset()
        alone = simulate_mod.simulate(nom, mpc, x, disturbance=wi)
        for name in ("x", "u", "status", "diverged_at", "u_cmd"):
            np.testing.assert_array_equal(getattr(loop, name), getattr(alone, name), err_msg=name)
        assert mpc.steps_qp == count and loop.step_time_s.shape == alone.step_time_s.shape
    assert int(together[0].diverged_at) > 0 > int(together[1].diverged_at)  # one of them diverges


def test_the_riccati_passes_and_the_condensed_qp_give_the_same_closed_loop(short_nominal):
    """Each path of the window QP where it applies: the same loop (bounds active at many steps), and the batch
    of loops with warm-started active sets the same as without."""
    nom = short_nominal
    lin = nominal_mod.linearize(nom)
    K = nominal_mod.tvlqr(lin, Q, [[R]], Q).K
    args = (lin.A, lin.B, nom.u, Q, R, H, -1.5, 15.0, lin.A_end, lin.B_end, lin.u_end, K)
    x0 = nom.x[0] + np.array([[0.3, 0.2, 0.3, 0.2], [0.5, -0.3, 0.2, 0.1]])
    loops = {}
    for solver in ("riccati", "daqp"):
        mpc = LTVMPC(*args, solver=solver)
        loops[solver] = simulate_mod.simulate(nom, mpc, x0), mpc.steps_qp
    (riccati, qp_r), (daqp, qp_d) = loops["riccati"], loops["daqp"]
    assert qp_r == qp_d > 50
    np.testing.assert_allclose(riccati.u, daqp.u, rtol=0, atol=1e-8)
