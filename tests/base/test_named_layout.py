"""Named parts of a flat vector: the CasADi and the numpy sides read the same numbers."""

import casadi as ca
import numpy as np

from flexlink.base.layout import Layout

L = Layout(A=(2, 3), b=(3,), c=())


def test_casadi_and_numpy_see_the_same_parts():
    v = np.arange(L.size, dtype=float)  # A = [[0, 1, 2], [3, 4, 5]] row-major, b = [6, 7, 8], c = 9
    parts = {k: np.array(ca.evalf(p)) for k, p in L.split(ca.DM(v)).items()}
    views = L.view(v)
    np.testing.assert_array_equal(parts["A"], [[0, 1, 2], [3, 4, 5]])
    np.testing.assert_array_equal(views["A"], parts["A"])
    np.testing.assert_array_equal(views["b"], parts["b"].ravel())
    assert L.size == 10 and views["c"] == 9 == parts["c"]
    np.testing.assert_array_equal(np.array(ca.evalf(L.join(**L.split(ca.DM(v))))).ravel(), v)


def test_views_write_through_and_pack_broadcasts():
    rows = L.pack((4,), A=np.ones((2, 3)), c=np.arange(4.0))
    assert rows.shape == (4, 10) and np.all(rows[:, :6] == 1) and np.all(rows[:, 6:9] == 0)
    np.testing.assert_array_equal(rows[:, 9], np.arange(4.0))
    L.view(rows)["b"][2] = [7, 8, 9]  # a view: the rows change
    np.testing.assert_array_equal(rows[2, 6:9], [7, 8, 9])
    L.view(rows[::-1])["A"][0, 1, 2] = 5.0  # of any strided rows too
    assert rows[3, 5] == 5.0
