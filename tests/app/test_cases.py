"""Task 4's cases (app/cases.py): both bounds at work, the horizons and the non-linear MPC, and their file."""

import numpy as np
import pytest

from flexlink.app import cases, config, trials
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import ACTIVE_TOL


def on_bounds(closed, bounds, dt):
    """The time [s] that the commanded torque spends on ``u_min`` and on ``u_max``."""
    u = closed.commanded
    return (np.count_nonzero(np.abs(u - bounds[0]) <= ACTIVE_TOL) * dt,
            np.count_nonzero(np.abs(u - bounds[1]) <= ACTIVE_TOL) * dt)


@pytest.fixture(scope="module")
def push_file(full_nominal, tmp_path_factory):
    """The push case of the default configuration, saved as ``main_task4.py`` saves its cases."""
    cfg = config.DEFAULT
    push = cases.push_case(cfg, full_nominal, linearize(full_nominal))
    found = cases.Cases([push], cases.push_torque(cfg, full_nominal), cfg.torque_bounds(), cfg.tracking.delta("task4"))
    folder = tmp_path_factory.mktemp("cases")
    return cases.save(cfg, folder, full_nominal, found), folder, push


def test_the_push_puts_each_bound_to_work_for_half_a_second_and_the_mpc_stays_within(push_file, full_nominal):
    path, folder, push = push_file
    data = np.load(path)
    bounds = tuple(data["bounds"])
    assert bounds == config.DEFAULT.torque_bounds() == (-1.5, 15.0)
    names = list(data["push_names"])
    assert names == ["LTV MPC (cost-to-go)", trials.CLIPPED, "TV-LQR, MPC weights"]
    u_mpc = data["push_0_u_cmd"]
    dt = config.DEFAULT.dt
    lower = np.count_nonzero(np.abs(u_mpc - bounds[0]) <= ACTIVE_TOL) * dt
    upper = np.count_nonzero(np.abs(u_mpc - bounds[1]) <= ACTIVE_TOL) * dt
    assert lower >= 0.5 and upper >= 0.5, (lower, upper)
    assert u_mpc.min() >= bounds[0] - 1e-9 and u_mpc.max() <= bounds[1] + 1e-9  # never leaves them
    u_free = data["push_2_u_cmd"]  # the unbounded TV-LQR brakes 3.6 N m below u_min, and then need not push
    assert u_free.min() < bounds[0] - 3.0 and u_free.max() < bounds[1]  # beyond u_max: its error stayed smaller
    # the push acts on the plant: the applied torque is the commanded one plus the push
    np.testing.assert_allclose(data["push_0_u"], u_mpc + data["push"], rtol=0, atol=1e-12)
    assert data["push"].max() == cases.PUSH[0] and np.count_nonzero(data["push"]) * dt == pytest.approx(cases.PUSH[1])


def test_the_cases_read_back_from_their_file_with_the_same_loops_and_metrics(push_file, full_nominal):
    path, folder, push = push_file
    back = cases.read(config.DEFAULT, folder, full_nominal)
    (again,) = back.scenarios
    for fresh, read in zip(push.runs, again.runs):
        assert (fresh.name, fresh.style, fresh.bounds) == (read.name, read.style, read.bounds)
        np.testing.assert_array_equal(fresh.closed.x, read.closed.x)
        assert fresh.metrics == read.metrics
    other = config.build([("mpc.horizon", 30, "test")])
    assert cases.read(other, folder, full_nominal) is None  # another configuration's file is not reused
