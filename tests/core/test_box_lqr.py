"""The box-constrained LQR of one input (``ltv_solver_LQR``: active sets of Riccati passes) against a dense
KKT solve of the same window (every state, input and multiplier), on the windows of the MPC along the nominal."""

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.linalg

from flexlink.base.fastcall import compiled
from flexlink.loop.nominal import linearize
from ltv_solver_LQR import BoxLQR, BoxPass, box_layouts, dare, solve_box_lqr
from reference import box_lqr_pass

Q = np.diag([200.0, 200.0, 1.0, 1.0])
R = 0.1
DELTA = np.array([0.286, 0.452, 0.402, 0.247])  # the report's perturbation of Task 4


def window(nominal, H, t=500, seed=0):
    """A window of ``H`` stages from step ``t`` of the nominal's linearization (padded by the final
    equilibrium), with drifts, gradients and a stage Hessian with cross terms, as an SQP iteration has them."""
    lin = linearize(nominal)
    A = np.concatenate([lin.A, np.repeat(lin.A_end[None], H, axis=0)])[t : t + H]
    B = np.concatenate([lin.B[:, :, 0], np.repeat(lin.B_end[None, :, 0], H, axis=0)])[t : t + H]
    rng = np.random.default_rng(seed)
    S = 0.3 * rng.standard_normal((H, 4))  # small enough that every stage Hessian stays positive definite
    Qs = Q + 0.5 * np.eye(4) * rng.uniform(0, 1, (H, 1, 1))
    W = np.concatenate([Qs.reshape(H, 16), S, np.full((H, 1), R)], axis=1)
    g = np.concatenate([rng.normal(0, 0.5, (H, 4)), rng.normal(0, 0.05, (H, 1))], axis=1)
    P = dare(lin.A_end, lin.B_end, Q, [[R]])[0]
    return dict(A=A, B=B, c=1e-3 * rng.standard_normal((H, 4)), W=W, g=g, P=P, p=rng.normal(0, 0.5, 4),
                x0=3 * DELTA)


def kkt_solve(w, lo, hi, active_lo, active_hi):
    """The window's QP with the inputs of the active set fixed at their bounds, as one KKT solve in every
    state, input and multiplier together (scipy's sparse LU): ``(x (H+1, 4), u (H,), lam (H, 4), mu (H,))``
    with ``lam_{i+1}`` the multiplier of the dynamics ``x_{i+1} = A x_i + B u_i + c`` and ``mu`` the gradient of
    the cost in the fixed inputs (the bounds' multipliers, signed)."""
    A, B, c, W, g = w["A"], w["B"], w["c"], w["W"], w["g"]
    H = len(A)
    nx, n = 4 * (H + 1), 5 * H + 4
    Hd, f = scipy.sparse.lil_matrix((n, n)), np.zeros(n)
    for i in range(H):
        xs, ui = slice(4 * i, 4 * i + 4), nx + i
        Hd[xs, xs], Hd[ui, xs], Hd[xs, ui], Hd[ui, ui] = W[i, :16].reshape(4, 4), W[i, 16:20], W[i, 16:20, None], \
            W[i, 20]
        f[xs], f[ui] = g[i, :4], g[i, 4]
    Hd[nx - 4 : nx, nx - 4 : nx], f[nx - 4 : nx] = w["P"], w["p"]
    C, d = scipy.sparse.lil_matrix((nx, n)), np.zeros(nx)
    C[:4, :4], d[:4] = np.eye(4), w["x0"]
    for i in range(H):
        rows = slice(4 * (i + 1), 4 * (i + 2))
        C[rows, 4 * (i + 1) : 4 * (i + 2)], C[rows, 4 * i : 4 * i + 4] = np.eye(4), -A[i]
        C[rows, nx + i] = -B[i, :, None]
        d[rows] = c[i]
    fixed = np.flatnonzero(active_lo + active_hi)
    E = scipy.sparse.csr_matrix((np.ones(len(fixed)), (np.arange(len(fixed)), nx + fixed)), shape=(len(fixed), n))
    G = scipy.sparse.vstack([C.tocsr(), E])
    kkt = scipy.sparse.bmat([[Hd.tocsr(), G.T], [G, None]], format="csc")
    sol = scipy.sparse.linalg.spsolve(kkt, np.concatenate([-f, d, np.where(active_lo[fixed] > 0, lo[fixed],
                                                                               hi[fixed])]))
    y = sol[n:]
    mu = np.zeros(H)
    mu[fixed] = -y[nx:]  # Hz + f + G'y = 0: the gradient in a fixed input is -y
    return sol[:nx].reshape(H + 1, 4), sol[nx:n], -y[4:nx].reshape(H, 4), mu


def bounds(free, case):
    """Bounds that leave ``free`` (the unconstrained inputs) alone, or cut it from below, above or both."""
    wide = np.abs(free).max() + 1.0
    lo = np.full_like(free, np.quantile(free, 0.3) if case in ("lower", "both") else -wide)
    hi = np.full_like(free, np.quantile(free, 0.7) if case in ("upper", "both") else wide)
    return lo, hi


def solve(w, lo, hi):
    return solve_box_lqr(w["A"], w["B"], w["W"], w["g"], w["P"], w["p"], w["x0"], lo, hi, c=w["c"])


@pytest.mark.parametrize("H", [5, 25, 400])
@pytest.mark.parametrize("case", ["none", "lower", "upper", "both"])
def test_the_box_lqr_equals_a_dense_kkt_solve(short_nominal, H, case):
    w = window(short_nominal, H)
    free = solve(w, -1e6 * np.ones(H), 1e6 * np.ones(H)).u
    lo, hi = bounds(free, case)
    sol = solve(w, lo, hi)
    assert sol.converged and sol.kkt <= 1e-12
    assert bool(sol.active_lo.any()) == (case in ("lower", "both"))
    assert bool(sol.active_hi.any()) == (case in ("upper", "both"))
    x, u, lam, mu = kkt_solve(w, lo, hi, sol.active_lo, sol.active_hi)
    # the active set is the QP's: the dense solve's multipliers have the signs of optimality, the others are inside
    scale = max(1.0, np.abs(mu).max())
    assert np.all(mu[sol.active_lo > 0] >= -1e-9 * scale) and np.all(mu[sol.active_hi > 0] <= 1e-9 * scale)
    assert np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9)
    np.testing.assert_allclose(sol.u, u, rtol=0, atol=1e-9 * max(1.0, np.abs(u).max()), err_msg="Wrong u")
    np.testing.assert_allclose(sol.x.reshape(H + 1, 4), x, rtol=0, atol=1e-9 * np.abs(x).max(), err_msg="Wrong x")
    np.testing.assert_allclose(sol.lam.reshape(H, 4), lam, rtol=0, atol=1e-9 * np.abs(lam).max(), err_msg="Wrong lam")
    np.testing.assert_allclose(sol.mu, mu, rtol=0, atol=1e-9 * scale, err_msg="Wrong mu")


@pytest.mark.parametrize("H", [25, 400])
def test_the_primal_active_set_method_alone_reaches_the_same_solution(short_nominal, H):
    """One primal-dual pass, then the primal method (the safeguard when the passes cycle): the same solution."""
    w = window(short_nominal, H, seed=1)
    free = solve(w, -1e6 * np.ones(H), 1e6 * np.ones(H)).u
    lo, hi = bounds(free, "both")
    fast = solve(w, lo, hi)
    L = box_layouts(4)
    box = BoxLQR(BoxPass(4, H), pdas_passes=1)
    for name, value in (("lin", L.lin.pack((H,), A=w["A"], B=w["B"], c=w["c"])), ("W", w["W"]), ("g", w["g"]),
                        ("V_end", L.value.pack(P=w["P"], p=w["p"])), ("x0", w["x0"]), ("lo", lo), ("hi", hi)):
        box.input(name)[:] = np.ravel(value)
    slow = box.solve(np.zeros(H), np.zeros(H))  # from the empty set: several changes for the primal method
    assert slow.converged and slow.passes > 2 and slow.kkt <= 1e-12
    np.testing.assert_array_equal(slow.active_lo, fast.active_lo)
    np.testing.assert_array_equal(slow.active_hi, fast.active_hi)
    np.testing.assert_allclose(slow.u, fast.u, rtol=0, atol=1e-12 * np.abs(fast.u).max())


def test_a_fixed_input_leaves_the_free_riccati_step_bit_for_bit():
    """``riccati_stage(fixed=0)`` is the free step exactly; ``fixed=1`` gives ``K = 0``, ``sigma = value`` and the
    cost-to-go of that input (checked against the value function by hand)."""
    import casadi as ca

    from ltv_solver_LQR import riccati_stage

    rng = np.random.default_rng(2)
    A, B, Qm = np.eye(4) + 0.1 * rng.standard_normal((4, 4)), rng.standard_normal((4, 1)), np.diag([2.0, 1, 1, 3])
    P, p, c, q = np.diag([5.0, 4, 3, 2]), rng.standard_normal((4, 1)), rng.standard_normal((4, 1)), rng.standard_normal(
        (4, 1))
    args = [ca.DM(v) for v in (P, p, A, B, Qm, [[0.5]], rng.standard_normal((1, 4)) * 0.1, q, [[0.2]], c)]
    free = [np.asarray(ca.evalf(v)) for v in riccati_stage(*args)]
    kept = [np.asarray(ca.evalf(v)) for v in riccati_stage(*args, ca.DM(0), ca.DM(7.0))]
    for a, b in zip(free, kept):
        np.testing.assert_array_equal(a, b)
    K, sigma, _, P_t, p_t = (np.asarray(ca.evalf(v)) for v in riccati_stage(*args, ca.DM(1), ca.DM(0.7)))
    assert np.all(K == 0) and sigma[0, 0] == 0.7
    S, r = np.asarray(args[6]), 0.2
    x = rng.standard_normal(4)
    u, x_next = 0.7, A @ x + B[:, 0] * 0.7 + c[:, 0]  # the stage's cost plus the value after it, with u fixed
    value = (0.5 * x @ Qm @ x + 0.5 * 0.5 * u**2 + u * (S @ x)[0] + q[:, 0] @ x + r * u
             + 0.5 * x_next @ P @ x_next + p[:, 0] @ x_next)
    value0 = 0.5 * 0.5 * u**2 + r * u + 0.5 * (B[:, 0] * u + c[:, 0]) @ P @ (B[:, 0] * u + c[:, 0]) + p[:, 0] @ (
        B[:, 0] * u + c[:, 0])
    assert 0.5 * x @ P_t @ x + p_t[:, 0] @ x + value0 == pytest.approx(value, rel=1e-12)


@pytest.mark.parametrize("H", [1, 25, 257, 700])
def test_the_chunked_pass_equals_one_function_of_the_whole_window(short_nominal, H):
    """``BoxPass`` (a backward and a forward scan in chunks of 256, 128, ..., 1 stages) against the pass written
    as one ``mapaccum`` of the whole window (``reference.box_lqr_pass``), from a guessed active set with both
    bounds in it: the same numbers, bit for bit."""
    from flexlink.base.fastcall import Buffered

    w = window(short_nominal, H, seed=3)
    L = box_layouts(4)
    data = dict(lin=L.lin.pack((H,), A=w["A"], B=w["B"], c=w["c"]), W=w["W"], g=w["g"],
                V_end=L.value.pack(P=w["P"], p=w["p"]), x0=w["x0"], lo=np.full(H, -0.5), hi=np.full(H, 0.5),
                active_lo=(np.arange(H) % 3 == 0).astype(float), active_hi=(np.arange(H) % 5 == 1).astype(float))
    chunked, whole = BoxPass(4, H), Buffered(compiled(box_lqr_pass(4, H)))
    for kernel in (chunked, whole):
        for name, value in data.items():
            kernel.input(name)[:] = np.ravel(value)
    assert whole.evaluate() == 0
    chunked.evaluate()
    assert chunked.status() == 0
    for name in ("x", "u", "mu", "lam", "next_lo", "next_hi"):
        np.testing.assert_array_equal(chunked.output(name), whole.output(name), err_msg=name)
    assert chunked.output("changed").sum() == whole.output("changed")[0] > 0  # the guess was not the solution
    assert chunked.output("residual").max() == whole.output("kkt")[0] > 0
