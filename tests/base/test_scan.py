"""``flexlink.base.scan``: chunks that cover every horizon, scans forward and backward against a plain loop,
and a compile that does not depend on the horizon."""

import casadi as ca
import numpy as np
import pytest

from flexlink.base.scan import LENGTHS, Scan, pieces


def test_the_pieces_cover_the_horizon_in_order_with_known_lengths():
    for H in list(range(1, 600)) + [4000, 4097]:
        chunks = pieces(H)
        assert [a for a, _ in chunks] == list(np.cumsum([0] + [c for _, c in chunks])[:-1]), H
        assert sum(c for _, c in chunks) == H and all(c in LENGTHS for _, c in chunks), H
        assert len(chunks) <= H // LENGTHS[-1] + len(LENGTHS) - 1, H
    with pytest.raises(ValueError, match="cannot cover 7 stages"):
        pieces(7, (2, 4))


def stage():
    """``(x, a, b) -> (x_next, y)`` with ``x_next = a * x + b`` and ``y = x_next ** 2 - x``: the carry and one
    stage output, each depending on the order of the stages."""
    x, a, b = ca.SX.sym("x", 2), ca.SX.sym("a", 2), ca.SX.sym("b", 1)
    nxt = a * x + b
    return ca.Function("affine_stage", [x, a, b], [nxt, nxt**2 - x], ["x", "a", "b"], ["x_next", "y"])


@pytest.mark.parametrize("jit", ["1", "0"])
@pytest.mark.parametrize("backward", [False, True])
@pytest.mark.parametrize("H", [1, 3, 25, 256, 700])
def test_a_scan_equals_a_loop_over_the_stages(monkeypatch, jit, backward, H):
    monkeypatch.setenv("FLEXLINK_JIT", jit)
    rng = np.random.default_rng(H)
    a, b, x0 = rng.uniform(-1.1, 1.1, (H, 2)), rng.normal(size=(H, 1)), rng.normal(size=2)
    s = Scan(stage(), H, backward=backward)
    s.input("a")[:], s.input("b")[:], s.initial[:] = a.ravel(), b.ravel(), x0
    s.evaluate()
    assert s.status() == 0
    carry, y = np.zeros((H + 1, 2)), np.zeros((H, 2))
    order = range(H - 1, -1, -1) if backward else range(H)
    x = x0
    carry[H if backward else 0] = x0
    for t in order:
        nxt = a[t] * x + b[t]
        y[t] = nxt**2 - x
        carry[t if backward else t + 1] = x = nxt
    np.testing.assert_allclose(s.carry.reshape(H + 1, 2), carry, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(s.output("y").reshape(H, 2), y, rtol=1e-14, atol=1e-14)


def test_a_bound_input_is_read_from_its_offset_row():
    """``bind(name, array, offset)``: stage ``t`` reads row ``t + offset`` (a backward pass's values as the next
    stage's input)."""
    H = 37
    s = Scan(stage(), H)
    b = np.arange(H + 1, dtype=float)
    s.bind("b", b, offset=1)
    s.input("a")[:] = 0.0  # x_next = b
    s.evaluate()
    np.testing.assert_array_equal(s.carry.reshape(H + 1, 2)[1:, 0], b[1:])
    with pytest.raises(ValueError, match="input b .* at least 39 numbers"):
        s.bind("b", b, offset=2)


def test_no_horizon_compiles_after_the_first(monkeypatch, tmp_path):
    """Every chunk length of a stage function and direction is one library: scans of other horizons load it."""
    monkeypatch.setenv("FLEXLINK_CACHE", str(tmp_path))
    monkeypatch.setenv("FLEXLINK_JIT", "1")
    Scan(stage(), 25)
    libraries = sorted(tmp_path.rglob("*.so"))
    assert len(libraries) == 1
    for H in (1, 99, 256, 1000):
        Scan(stage(), H).evaluate()
        Scan(stage(), H, backward=True).evaluate()
    assert len(sorted(tmp_path.rglob("*.so"))) == 2  # the backward one, once


def test_a_stage_function_with_a_matrix_input_is_refused_and_a_bad_initial_carry_too():
    x, m = ca.SX.sym("x", 2), ca.SX.sym("m", 2, 2)
    with pytest.raises(ValueError, match="dense column vectors"):
        Scan(ca.Function("matrix_stage", [x, m], [m @ x]), 4)
    with pytest.raises(ValueError, match="initial carry .* 2 contiguous float64"):
        Scan(stage(), 4).bind_initial(np.zeros(2, dtype=np.float32))


def test_without_a_compiler_one_chunk_covers_the_window(monkeypatch):
    monkeypatch.setenv("FLEXLINK_JIT", "0")
    assert [c for _, c, _ in Scan(stage(), 300)._chunks] == [300]
