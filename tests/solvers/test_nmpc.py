"""The non-linear MPC (real-time iteration and SQP) against IPOPT, dense KKT solves, the model's own
derivatives and the LTV MPC; its batch against its single loops."""

import casadi as ca
import numpy as np
import pytest

import dynamics
from flexlink.app import config, runs
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import gain_loop, simulate
from flexlink.solvers.nmpc import PATH_QP, PATH_UNCONSTRAINED, STATUS_OK, NonlinearMPC
from flexlink.solvers.ocp_ipopt import WindowNLP
from ltv_solver_LQR import dare, solve_lqr
from reference import window_kkt
from solver_MPC import terminal_weights

DELTA = np.array(config.REPORT_PERTURBATIONS["task4"])


def build(nominal, *settings):
    """The MPC of ``config`` with ``settings`` on ``nominal``, and the configuration."""
    cfg = config.build([(path, value, "test") for path, value in settings])
    return runs.build_mpc(cfg, nominal, linearize(nominal))[0], cfg


def nonlinear(nominal, iterations=1):
    return build(nominal, ("mpc.kind", "nonlinear"), ("mpc.sqp_iterations", iterations))


def window_reference(nominal, cfg, t):
    """The window problem of step ``t``, built here from the model and the LTV MPC's terminal weights: the
    nominal continued by the final equilibrium's torque, ``P_t``."""
    H, (Q, R, _) = cfg.mpc.horizon, cfg.mpc.matrices()
    lin = linearize(nominal)
    x, u = list(nominal.x), list(nominal.u)
    while len(u) < nominal.steps + H:
        x.append(dynamics.step(x[-1], lin.u_end, nominal.params, nominal.dt, nominal.method))
        u.append(lin.u_end)
    lqr = solve_lqr(lin.A, lin.B, Q, R, dare(lin.A_end, lin.B_end, Q, R)[0])
    P = terminal_weights(lin.A, lin.B, Q, float(R[0, 0]), H, "cost-to-go", lin.A_end, lin.B_end, None, lqr.P)[t]
    return np.array(x[t : t + H + 1]), np.array(u[t : t + H]), P


def test_the_nominal_is_a_fixed_point(full_nominal):
    nom = full_nominal
    mpc, _ = nonlinear(nom)
    closed = simulate(nom, mpc, nom.x[0])
    assert np.abs(closed.u - nom.u).max() <= 1e-10
    assert np.abs(closed.x - nom.x).max() <= 1e-10
    head = nom.head(600)
    batch = simulate(head, mpc, np.stack([head.x[0], head.x[0]]))
    assert np.abs(batch.u - head.u).max() <= 1e-10


def test_the_windows_are_the_nominal_continued_by_the_final_equilibrium(full_nominal):
    nom = full_nominal
    mpc, cfg = nonlinear(nom)
    for t in (0, 3000, nom.steps - 1):  # the last window runs 24 steps past the end
        x_ref, u_ref, P = window_reference(nom, cfg, t)
        win = mpc.prepare_window(t)
        np.testing.assert_allclose(win.x_ref, x_ref, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(win.u_ref, u_ref)
        np.testing.assert_allclose(win.P, P, rtol=1e-12)


@pytest.mark.parametrize("exact", [False, True])
def test_the_window_qp_equals_a_dense_kkt_solve(full_nominal, exact):
    nom = full_nominal
    mpc, cfg = nonlinear(nom)
    Q, R, _ = cfg.mpc.matrices()
    rng = np.random.default_rng(5)
    t, H = 2500, cfg.mpc.horizon  # in the transition; a point off the nominal: the defects are not zero
    x_ref, u_ref, P = window_reference(nom, cfg, t)
    x_bar, u_bar = x_ref + 0.05 * rng.standard_normal(x_ref.shape), u_ref + 0.3 * rng.standard_normal(H)
    lam = 20 * rng.standard_normal((H, 4)) if exact else None
    win = mpc.prepare_window(t, x_bar, u_bar, lam)
    A, B = dynamics.jacobians(x_bar[:-1], u_bar, nom.params, nom.dt)
    np.testing.assert_allclose(win.A, A, rtol=1e-12, atol=1e-14, err_msg="Wrong A")
    np.testing.assert_allclose(win.B, B[:, :, 0], rtol=1e-12, atol=1e-14, err_msg="Wrong B")
    np.testing.assert_allclose(win.c, dynamics.step(x_bar[:-1], u_bar, nom.params, nom.dt) - x_bar[1:], atol=1e-14)
    W = np.tile(np.concatenate([Q.ravel(), np.zeros(4), R.ravel()]), (H, 1))
    if exact:  # the Lagrangian's Hessian: the cost's plus lam_{i+1}' f's, from the model's own Hessian
        for i in range(H):
            Hm = dynamics.step_hessian(x_bar[i], u_bar[i], lam[i], nom.params, nom.dt)
            W[i] += np.concatenate([Hm[:4, :4].ravel(), Hm[4, :4], [Hm[4, 4]]])
    np.testing.assert_allclose(win.W, W, rtol=1e-12, atol=1e-12, err_msg="Wrong W")
    dx = x_bar[0] - nom.x[t] + np.array([1e-3, -2e-3, 1e-3, 0.0])
    move = mpc.solve_window(dx)
    dense = window_kkt(A, B[:, :, 0], win.c, W, P, x_bar, u_bar, x_ref, u_ref, Q, float(R[0, 0]),
                       dx - (x_bar[0] - nom.x[t]))
    assert move.path == PATH_UNCONSTRAINED and move.status == STATUS_OK
    scale = np.abs(dense.du).max()
    np.testing.assert_allclose(move.du, dense.du, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(move.dx, dense.dx, rtol=0, atol=1e-9 * max(1, np.abs(dense.dx).max()))
    np.testing.assert_allclose(move.lam, dense.lam, rtol=0, atol=1e-9 * np.abs(dense.lam).max())


def stagewise_qp(win, dx0, Q, R, u_min, u_max):
    """The window's QP with its bounds, not condensed (states and inputs as variables), by qpOASES."""
    H = len(win.u_bar)
    opti = ca.Opti("conic")
    DX, DU = opti.variable(4, H + 1), opti.variable(1, H)
    J = 0
    for i in range(H):
        e = win.x_bar[i] + DX[:, i] - win.x_ref[i]
        J += 0.5 * (ca.bilin(Q, e, e) + R * (win.u_bar[i] + DU[i] - win.u_ref[i]) ** 2)
        opti.subject_to(DX[:, i + 1] == win.A[i] @ DX[:, i] + win.B[i] * DU[i] + win.c[i])
    e = win.x_bar[H] + DX[:, H] - win.x_ref[H]
    opti.minimize(J + 0.5 * ca.bilin(win.P, e, e))
    opti.subject_to(DX[:, 0] == dx0)
    opti.subject_to(opti.bounded(u_min - win.u_bar, DU.T, u_max - win.u_bar))
    opti.solver("qpoases", {"printLevel": "none"})
    sol = opti.solve()
    return np.asarray(sol.value(DX)).T, np.asarray(sol.value(DU)).ravel()


@pytest.mark.parametrize("solver", ["riccati", "daqp", "qpoases", "osqp", "proxqp"])
def test_with_active_bounds_the_window_qp_equals_a_stagewise_qp(full_nominal, solver):
    nom = full_nominal
    mpc, cfg = build(nom, ("mpc.kind", "nonlinear"), ("mpc.solver", solver))
    Q, R, _ = cfg.mpc.matrices()
    u_min, u_max = cfg.torque_bounds()
    win = mpc.prepare_window(0)
    dx = 3 * DELTA  # far out: the unconstrained move leaves the bounds
    move = mpc.solve_window(dx)
    dX, dU = stagewise_qp(win, dx, Q, float(R[0, 0]), u_min, u_max)
    u = win.u_bar + move.du
    assert move.path == PATH_QP and move.status == STATUS_OK
    assert np.count_nonzero((u <= u_min + 1e-9) | (u >= u_max - 1e-9)) >= 3, "the test needs active bounds"
    assert u.min() >= u_min - 1e-9 and u.max() <= u_max + 1e-9
    np.testing.assert_allclose(move.du, dU, atol=1e-6)
    np.testing.assert_allclose(move.dx, dX, atol=1e-6)


@pytest.mark.parametrize("solver", ["daqp", "riccati"])
def test_a_failed_qp_applies_the_clipped_unconstrained_move_and_counts_a_fallback(full_nominal, solver, monkeypatch):
    nom = full_nominal
    cfg = config.build([("mpc.kind", "nonlinear", "test")])
    lin = linearize(nom)
    Q, R, _ = cfg.mpc.matrices()
    P_end, K_end = dare(lin.A_end, lin.B_end, Q, R)
    lqr = solve_lqr(lin.A, lin.B, Q, R, P_end)
    W = terminal_weights(lin.A, lin.B, Q, float(R[0, 0]), 25, "cost-to-go", lin.A_end, lin.B_end, None, lqr.P)
    mpc = NonlinearMPC(nom.model, nom.x, nom.u, Q, float(R[0, 0]), 25, *cfg.torque_bounds(), W, lqr.K, K_end,
                       lin.u_end, solver=solver, solver_options={"daqp": {"iter_limit": 1}})  # far too few: it fails
    if solver == "riccati":  # passes that do not settle
        solve = mpc._qp.solve
        monkeypatch.setattr(mpc._qp, "solve", lambda lo, hi: solve(lo, hi)._replace(converged=False))
    win = mpc.prepare_window(0)
    move = mpc.solve_window(3 * DELTA)
    assert move.path == PATH_QP and move.status != STATUS_OK and mpc.fallbacks == 1
    free = window_kkt(win.A, win.B, win.c, win.W, win.P, win.x_bar, win.u_bar, win.x_ref, win.u_ref, Q,
                      float(R[0, 0]), 3 * DELTA).du  # the window's unconstrained move, by a dense solve
    np.testing.assert_allclose(win.u_bar + move.du, np.clip(win.u_bar + free, -1.5, 15.0), rtol=0, atol=1e-9)


@pytest.mark.vm_slow
def test_converged_sqp_gives_ipopts_first_move_on_the_window(full_nominal):
    nom = full_nominal
    mpc, cfg = nonlinear(nom, 20)
    closed = simulate(nom.head(1300), mpc, nom.x[0] + 2 * DELTA)
    Q, R, _ = cfg.mpc.matrices()
    u_min, u_max = cfg.torque_bounds()
    ipopt = WindowNLP(nom.model, cfg.mpc.horizon, Q, float(R[0, 0]))
    steps = [0, 1, 2, 3, 5, 8, 12, 17, 25, 35, 50, 75, 100, 150, 250, 400, 600, 800, 1000, 1250]
    assert np.count_nonzero(mpc.paths[steps] == PATH_QP) >= 8  # bounds active at several of them
    for t in steps:
        x_ref, u_ref, P = window_reference(nom, cfg, t)
        sol = ipopt.solve(closed.x[t], x_ref, u_ref, P, u_min, u_max)
        assert sol.success, (t, sol.status)
        assert closed.u[t] == pytest.approx(sol.u[0], abs=1e-7), f"step {t}"


@pytest.mark.vm_slow
def test_near_the_nominal_the_nmpc_approaches_the_ltv_mpc(full_nominal):
    nom = full_nominal
    rti, _ = nonlinear(nom)
    ltv, _ = build(nom)
    gaps = []
    for scale in (0.1, 0.01):
        x0 = nom.x[0] + scale * DELTA
        u_ltv, u_rti = simulate(nom, ltv, x0).u, simulate(nom, rti, x0).u
        gaps.append(np.abs(u_rti - u_ltv).max() / np.abs(u_ltv - nom.u).max())
    assert gaps[1] < 1e-4 and gaps[1] < 0.02 * gaps[0], gaps  # second order in delta, at least


@pytest.mark.vm_slow
def test_a_batch_equals_its_loops_one_by_one_and_drops_a_diverged_one(full_nominal):
    nom = full_nominal.head(1200)
    mpc, _ = nonlinear(nom)
    deltas = np.array([DELTA, 3 * DELTA, [np.nan, 0, 0, 0], -DELTA])
    batch = simulate(nom, mpc, nom.x[0] + deltas)
    assert batch.diverged_at[2] == 1 and np.all(batch.diverged_at[[0, 1, 3]] == -1)
    for i in (0, 1, 3):
        one = simulate(nom, mpc, nom.x[0] + deltas[i])
        np.testing.assert_allclose(batch.x[i], one.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.u[i], one.u, rtol=0, atol=1e-12)
    sqp, _ = nonlinear(nom, 5)
    batch = simulate(nom, sqp, nom.x[0] + deltas[[0, 1]])
    np.testing.assert_allclose(batch.u[1], simulate(nom, sqp, nom.x[0] + deltas[1]).u, rtol=0, atol=1e-12)


@pytest.mark.vm_slow
def test_from_four_times_the_reports_delta_the_nmpc_settles_where_the_linear_trackers_are_lost(full_nominal):
    nom = full_nominal
    mpc, cfg = nonlinear(nom)
    x0 = nom.x[0] + 4 * DELTA
    m = runs.metrics_of(cfg, nom, simulate(nom, mpc, x0), cfg.torque_bounds())
    assert m.status == "settled" and m.last_window_error < 1e-5 and m.bound_violation == 0.0
    ltv, K = runs.build_mpc(config.DEFAULT, nom, linearize(nom))
    for closed in (simulate(nom, ltv, x0), gain_loop(nom, K, x0)):
        lost = runs.metrics_of(cfg, nom, closed)
        assert lost.status == "lost" and lost.final_error > 4.0


def test_under_real_conditions_the_nmpc_holds_the_bounds_of_the_commanded_torque(short_results):
    # angles only with noise, a heavier plant, offset-free: the shift moves the model's torque
    settings = [("task2.T", 10.0), ("tracking.measure", "positions"), ("tracking.noise", (1e-4,)),
                ("tracking.mass_mismatch", 0.05), ("tracking.offset_free", True), ("mpc.kind", "nonlinear"),
                ("tracking.perturbation", (0.1, 0.1, 0.0, 0.0))]
    cfg = config.build([(path, value, "test") for path, value in settings])
    from flexlink.app import pipeline

    nom = pipeline.ensure_nominal(cfg, short_results, log=lambda line: None)
    run = runs.run_task4(cfg, nom)
    closed, m = run.closed, run.metrics
    u_min, u_max = cfg.torque_bounds()
    assert closed.d_hat is not None and np.abs(closed.d_hat[-1]) > 0.1  # the heavier arm, as a disturbance
    assert closed.commanded.min() >= u_min - 1e-9 and closed.commanded.max() <= u_max + 1e-9
    assert m.status != "diverged" and run.mpc.fallbacks == 0 and np.any(closed.bound_active(u_min, u_max))
    assert np.all(np.isfinite(closed.x))


def closed_loop_cost(run, cfg):
    """``1/2 sum_t (e_t' Q e_t + R du_t^2)`` of a Task 4 run with the MPC's weights."""
    Q, R, _ = cfg.mpc.matrices()
    e, du = (run.closed.x - run.nominal.x)[:-1], run.closed.u - run.nominal.u
    return 0.5 * (np.einsum("ti,ij,tj->", e, Q, e) + R[0, 0] * (du**2).sum())


@pytest.mark.parametrize("param_set", [1, 2, 3])
@pytest.mark.slow
def test_on_every_set_the_nmpc_tracks_about_as_well_as_the_ltv_mpc_at_a_lower_cost(param_set, full_results):
    from flexlink.app import pipeline

    cfg = config.build([("set", param_set, "test")])
    nom = pipeline.ensure_nominal(cfg, full_results, log=lambda line: None)
    ltv = runs.run_task4(cfg, nom)
    nmpc = runs.run_task4(config.build([("mpc.kind", "nonlinear", "test")], base=cfg), nom)
    m = nmpc.metrics
    assert m.status not in ("lost", "diverged") and m.bound_violation == 0.0 and nmpc.mpc.fallbacks == 0
    assert closed_loop_cost(nmpc, cfg) < closed_loop_cost(ltv, cfg)  # what both minimize
    # the slow modes keep 1.5 to 3 % more of the start after the NMPC's transient (converged SQP too)
    assert m.last_window_error <= 1.05 * ltv.metrics.last_window_error


@pytest.mark.parametrize("iterations", [1, 5])
def test_the_riccati_passes_and_the_condensed_qp_give_the_same_closed_loop(full_nominal, iterations):
    """The NMPC with each path of its window QP (real-time iteration and SQP), over a transient with bounds
    active: the same torques to 1e-8 N m, one loop and a batch."""
    nom = full_nominal.head(400)
    loops = {}
    for solver in ("riccati", "daqp"):
        mpc, _ = build(nom, ("mpc.kind", "nonlinear"), ("mpc.sqp_iterations", iterations), ("mpc.solver", solver))
        assert mpc.solver_name == solver
        one = simulate(nom, mpc, nom.x[0] + 3 * DELTA)
        qp = mpc.steps_qp
        loops[solver] = one, qp, simulate(nom, mpc, nom.x[0] + np.stack([3 * DELTA, -2 * DELTA]))
    assert loops["riccati"][1] == loops["daqp"][1] > 30
    np.testing.assert_allclose(loops["riccati"][0].u, loops["daqp"][0].u, rtol=0, atol=1e-8)
    np.testing.assert_allclose(loops["riccati"][2].u, loops["daqp"][2].u, rtol=0, atol=1e-8)
    np.testing.assert_allclose(loops["riccati"][2].u[0], loops["riccati"][0].u, rtol=0, atol=1e-12)
