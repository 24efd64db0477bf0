"""The Riccati LQR solver against a dense KKT solve and closed forms."""

import numpy as np
import pytest
import scipy.linalg

import dynamics
import equilibrium
from flexlink.base.errors import NumericalError
from ltv_solver_LQR import dare, lqr_rollout, solve_lqr


def random_problem(rng, T=7, n=3, m=2):
    A = rng.normal(size=(T, n, n)) * 0.6
    B = rng.normal(size=(T, n, m))
    Q, R, S = [], [], []
    for _ in range(T):
        L = rng.normal(size=(n + m, n + m))
        W = L @ L.T + 0.5 * np.eye(n + m)  # positive definite stage Hessian
        Q.append(W[:n, :n]), S.append(W[n:, :n]), R.append(W[n:, n:])
    L = rng.normal(size=(n, n))
    return dict(
        A=A, B=B, Q=np.array(Q), R=np.array(R), S=np.array(S), QT=L @ L.T + np.eye(n),
        q=rng.normal(size=(T, n)), r=rng.normal(size=(T, m)), qT=rng.normal(size=n), c=rng.normal(size=(T, n)),
    )


def dense_kkt(prob, x0):
    """Solve the same LQR as one equality-constrained QP in all states and inputs."""
    A, B = prob["A"], prob["B"]
    T, n, m = B.shape
    nz = (T + 1) * n + T * m
    xi = lambda t: slice(t * n, (t + 1) * n)  # noqa: E731
    ui = lambda t: slice((T + 1) * n + t * m, (T + 1) * n + (t + 1) * m)  # noqa: E731
    H = np.zeros((nz, nz))
    h = np.zeros(nz)
    for t in range(T):
        H[xi(t), xi(t)] = prob["Q"][t]
        H[ui(t), ui(t)] = prob["R"][t]
        H[ui(t), xi(t)] = prob["S"][t]
        H[xi(t), ui(t)] = prob["S"][t].T
        h[xi(t)] = prob["q"][t]
        h[ui(t)] = prob["r"][t]
    H[xi(T), xi(T)] = prob["QT"]
    h[xi(T)] = prob["qT"]
    E = np.zeros(((T + 1) * n, nz))
    e = np.zeros((T + 1) * n)
    E[:n, xi(0)] = np.eye(n)
    e[:n] = x0
    for t in range(T):
        rows = slice((t + 1) * n, (t + 2) * n)
        E[rows, xi(t + 1)] = np.eye(n)
        E[rows, xi(t)] = -A[t]
        E[rows, ui(t)] = -B[t]
        e[rows] = prob["c"][t]
    KKT = np.block([[H, E.T], [E, np.zeros((E.shape[0], E.shape[0]))]])
    sol = np.linalg.solve(KKT, np.concatenate([-h, e]))
    z, nu = sol[:nz], sol[nz:]
    x = z[: (T + 1) * n].reshape(T + 1, n)
    u = z[(T + 1) * n :].reshape(T, m)
    return x, u, nu[:n]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_affine_lqr_matches_dense_kkt(seed):
    rng = np.random.default_rng(seed)
    prob = random_problem(rng)
    x0 = rng.normal(size=3)
    sol = solve_lqr(**prob)
    traj = lqr_rollout(sol, prob["A"], prob["B"], x0, c=prob["c"])
    x_kkt, u_kkt, nu0 = dense_kkt(prob, x0)
    np.testing.assert_allclose(traj.x, x_kkt, atol=1e-9, err_msg="LQR states differ from the KKT solution")
    np.testing.assert_allclose(traj.u, u_kkt, atol=1e-9, err_msg="LQR inputs differ from the KKT solution")
    # The multiplier of x_0 = x0 is minus the value-function gradient P_0 x0 + p_0.
    np.testing.assert_allclose(-nu0, sol.P[0] @ x0 + sol.p[0], atol=1e-9, err_msg="Wrong P_0, p_0")
    assert sol.K.shape == (7, 2, 3) and sol.sigma.shape == (7, 2) and sol.P.shape == (8, 3, 3)


def test_scalar_input_lqr_without_affine_terms_matches_kkt():
    rng = np.random.default_rng(5)
    T, n = 30, 4
    A = np.eye(n) + 0.05 * rng.normal(size=(T, n, n))
    B = rng.normal(size=(T, n, 1))
    prob = dict(A=A, B=B, Q=np.diag([100.0, 100.0, 1.0, 1.0]), R=np.array([[0.1]]), QT=np.eye(n))
    sol = solve_lqr(**prob)
    full = dict(prob, Q=np.broadcast_to(prob["Q"], (T, n, n)), R=np.broadcast_to(prob["R"], (T, 1, 1)),
                S=np.zeros((T, 1, n)), q=np.zeros((T, n)), r=np.zeros((T, 1)), qT=np.zeros(n), c=np.zeros((T, n)))
    x0 = rng.normal(size=n)
    x_kkt, u_kkt, _ = dense_kkt(full, x0)
    traj = lqr_rollout(sol, A, B, x0)
    np.testing.assert_allclose(traj.u, u_kkt, atol=1e-9)
    np.testing.assert_allclose(sol.sigma, 0.0, atol=0)


def test_scalar_dare_matches_closed_form():
    a, b, q, r = 1.2, 0.5, 2.0, 0.3
    # P solves b^2 P^2 + (r - a^2 r - q b^2) P - q r = 0; the stabilizing root is positive.
    coeffs = [b**2, r - a**2 * r - q * b**2, -q * r]
    P_closed = max(np.roots(coeffs).real)
    P, K = dare([[a]], [[b]], [[q]], [[r]])
    assert P[0, 0] == pytest.approx(P_closed, rel=1e-12)
    assert K[0, 0] == pytest.approx(-a * b * P_closed / (r + b**2 * P_closed), rel=1e-12)
    assert abs(a + b * K[0, 0]) < 1


def test_time_invariant_tvlqr_gain_converges_to_scalar_dare():
    a, b, q, r = 0.95, 0.1, 1.0, 0.01
    T = 2000
    sol = solve_lqr(np.full((T, 1, 1), a), np.full((T, 1, 1), b), [[q]], [[r]], [[0.0]])
    P_closed = max(np.roots([b**2, r - a**2 * r - q * b**2, -q * r]).real)
    assert sol.P[0, 0, 0] == pytest.approx(P_closed, rel=1e-10)
    assert sol.K[0, 0, 0] == pytest.approx(-a * b * P_closed / (r + b**2 * P_closed), rel=1e-10)


def test_tvlqr_gain_converges_to_dare_of_the_arm():
    p = dynamics.PARAMETER_SETS[1]
    _, (x_eq2, u_eq2) = equilibrium.equilibria(p)
    A, B = dynamics.jacobians(x_eq2, u_eq2, p)
    Q, R = np.diag([100.0, 100.0, 1.0, 1.0]), np.array([[1.0]])
    P_dare, K_dare = dare(A, B, Q, R)
    # The DARE solution is a fixed point of one Riccati step ...
    BtP = B.T @ P_dare
    residual = Q + A.T @ P_dare @ A - (BtP @ A).T @ np.linalg.solve(R + BtP @ B, BtP @ A) - P_dare
    assert np.abs(residual).max() <= 1e-9 * np.abs(P_dare).max()
    assert np.abs(np.linalg.eigvals(A + B @ K_dare)).max() < 1
    # ... and the finite-horizon gain at t = 0 converges to it for a long horizon.
    T = 6000
    sol = solve_lqr(np.broadcast_to(A, (T, 4, 4)), np.broadcast_to(B, (T, 4, 1)), Q, R, Q)
    np.testing.assert_allclose(sol.P[0], P_dare, rtol=1e-8)
    np.testing.assert_allclose(sol.K[0], K_dare, rtol=1e-8)


def test_ill_posed_and_malformed_problems_are_rejected():
    T = 3
    A, B = np.tile(np.eye(2), (T, 1, 1)), np.ones((T, 2, 1))
    with pytest.raises(NumericalError, match="LQR not well posed") as err:
        solve_lqr(A, B, np.eye(2), [[-10.0]], np.zeros((2, 2)))
    assert err.value.status == "not_well_posed"
    with pytest.raises(ValueError, match=r"Q must have shape \(2, 2\) or \(3, 2, 2\), got \(3, 3\)"):
        solve_lqr(A, B, np.eye(3), [[1.0]], np.eye(2))
    with pytest.raises(ValueError, match=r"B must have shape \(3, 2, m\)"):
        solve_lqr(A, np.ones((2, 2, 1)), np.eye(2), [[1.0]], np.eye(2))
    with pytest.raises(ValueError, match="q must be finite"):
        solve_lqr(A, B, np.eye(2), [[1.0]], np.eye(2), q=np.full((T, 2), np.nan))
    with pytest.raises(ValueError, match=r"x0 must have shape \(2,\)"):
        lqr_rollout(solve_lqr(A, B, np.eye(2), [[1.0]], np.eye(2)), A, B, np.zeros(3))


@pytest.mark.parametrize("param_set", [1, 2, 3])
@pytest.mark.parametrize("weights", [((100.0, 100.0, 1.0, 1.0), 1.0), ((200.0, 200.0, 1.0, 1.0), 0.1)])
def test_dare_matches_scipy_at_the_final_equilibrium(param_set, weights):
    p = dynamics.PARAMETER_SETS[param_set]
    _, (x_eq2, u_eq2) = equilibrium.equilibria(p)
    A, B = dynamics.jacobians(x_eq2, u_eq2, p)
    Q, R = np.diag(weights[0]), np.array([[weights[1]]])
    P, K = dare(A, B, Q, R)
    P_ref = scipy.linalg.solve_discrete_are(A, B, Q, R)
    np.testing.assert_allclose(P, P_ref, rtol=1e-8, atol=1e-8 * np.abs(P_ref).max())
    K_ref = -np.linalg.solve(R + B.T @ P_ref @ B, B.T @ P_ref @ A)
    np.testing.assert_allclose(K, K_ref, rtol=1e-7, atol=1e-9 * np.abs(K_ref).max())
    assert np.abs(np.linalg.eigvals(A + B @ K)).max() < 1  # stabilizing


@pytest.mark.parametrize("seed", range(6))
def test_dare_matches_scipy_on_random_stabilizable_pairs(seed):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(2, 6), rng.integers(1, 3)
    A = rng.normal(size=(n, n))  # often unstable
    B = rng.normal(size=(n, m))  # a random B makes (A, B) controllable almost surely
    L = rng.normal(size=(n, n))
    Q = L @ L.T + 0.1 * np.eye(n)
    M = rng.normal(size=(m, m))
    R = M @ M.T + 0.1 * np.eye(m)
    P, _ = dare(A, B, Q, R)
    P_ref = scipy.linalg.solve_discrete_are(A, B, Q, R)
    np.testing.assert_allclose(P, P_ref, rtol=1e-7, atol=1e-9 * np.abs(P_ref).max())


def test_the_dare_of_weights_too_far_apart_is_a_numerical_error_with_its_status():
    A, B = dynamics.jacobians(np.array([np.pi / 2, -np.pi / 2, 0, 0]), 14.715)  # at x_eq2, unstable
    with pytest.raises(NumericalError, match="dare: the Riccati equation of these weights") as err:
        dare(A, B, np.eye(4), [[1e-100]])
    assert err.value.status == "singular"
