"""The tracking weights of Sets 2 and 3 (cost.TRACKING_WEIGHTS) and the study that chose them."""

import numpy as np
import pytest

from cost import TRACKING_WEIGHTS, tracking_weights
from flexlink.app import config, pipeline, runs, weight_study
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import simulate


@pytest.fixture(scope="module")
def heavy(tmp_path_factory):
    """``{set: (Config, Nominal, Linearization)}`` of Sets 2 and 3 with their default weights, T = 30.5 s."""
    folder = tmp_path_factory.mktemp("heavy")
    out = {}
    for s in (2, 3):
        c = config.build([("set", s, "test")])
        nominal = pipeline.ensure_nominal(c, folder, log=lambda line: None)
        out[s] = (c, nominal, linearize(nominal))
    return out


def set1_weights(c):
    """``c`` with Set 1's tracking and MPC weights."""
    return weight_study._with(c, {tracker: tracking_weights(1, tracker) for tracker in ("tvlqr", "mpc")})


def test_the_grid_chooses_the_default_weights_of_sets_2_and_3(heavy):
    for s, (c, nominal, lin) in heavy.items():
        rows, arrays = weight_study._grid(c, nominal, lin)
        best = weight_study.candidates()[int(np.argmin(arrays["grid_last"]))]
        assert best == TRACKING_WEIGHTS[s].tvlqr == TRACKING_WEIGHTS[s].mpc == (c.tracking.Q, c.tracking.R)
        assert arrays["grid_last"].min() <= c.tracking.settle_tol  # they settle at the report's horizon
        # the physical limit: no candidate makes link 2's swing at x_eq2 decay faster than it does uncontrolled
        assert arrays["grid_rate"].max() < weight_study.swing_rate(lin, c.dt)


@pytest.mark.parametrize("s", [2, 3])
def test_the_default_weights_lower_the_last_5_s_error_tenfold_against_set_1s(heavy, s):
    """Task 3's TV-LQR and the LTV MPC of Task 4, from the report's perturbations (the NMPC: the next test)."""
    c, nominal, lin = heavy[s]
    old = set1_weights(c)
    assert (old.mpc.Q, old.mpc.R) == ((200.0, 200.0, 1.0, 1.0), 0.1) and old.tracking.Q != c.tracking.Q
    tvlqr = [runs.run_task3(k, nominal, lin).metrics.last_window_error for k in (old, c)]
    mpc = [mpc_last(k, nominal, lin) for k in (old, c)]
    for before, after in (tvlqr, mpc):
        assert after * 10 <= before, (s, before, after)


def mpc_last(c, nominal, lin):
    """The largest error over the last 5 s of Task 4's MPC of ``c`` from the report's perturbation (the loop of
    ``runs.run_task4``, without its two TV-LQR baselines)."""
    mpc, _ = runs.build_mpc(c, nominal, lin)
    closed = simulate(nominal, mpc, nominal.x[0] + c.tracking.delta("task4"))
    return runs.metrics_of(c, nominal, closed, (mpc.u_min, mpc.u_max)).last_window_error


@pytest.mark.parametrize("s", [2, 3])
def test_the_default_weights_lower_the_nmpcs_last_5_s_error_tenfold(heavy, s):
    c, nominal, lin = heavy[s]
    before, after = (mpc_last(config.build([("mpc.kind", "nonlinear", "test")], base=k), nominal, lin)
                     for k in (set1_weights(c), c))
    assert after * 10 <= before, (s, before, after)
