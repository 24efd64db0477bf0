"""The size estimates of app.limits: upper bounds of the memory that runs really take (tracemalloc), and the
largest values that fit named exactly."""

import tracemalloc

import numpy as np
import pytest

from conftest import short_config
from flexlink import cli
from flexlink.app import config, limits, optimal_trajectory, runs, trials
from flexlink.base.errors import InputError
from flexlink.loop.nominal import linearize
from solver_MPC import condense_block, memory_estimate


def peak(fn):
    """The peak of the memory traced while ``fn()`` runs [bytes], and what it returned."""
    tracemalloc.start()
    try:
        value = fn()
        return tracemalloc.get_traced_memory()[1], value
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("T, iterations", [(2.0, 3), (10.0, 12)])
def test_newtons_estimate_bounds_its_peak(T, iterations):
    cfg = config.build([("task2.T", T, "t"), ("newton.tol", 1e-300, "t"), ("newton.max_iter", iterations, "t")])
    optimal_trajectory.solve(cfg, "task2")  # kernels loaded before the measurement
    used, run = peak(lambda: optimal_trajectory.solve(cfg, "task2"))
    assert run.result.iterations == iterations  # every iteration was taken: the histories are full
    assert used <= limits.newton_bytes(run.cost.N, iterations) < 3 * used + limits.FIXED


def test_the_estimate_bounds_the_peak_of_task_4(short_nominal):
    cfg = short_config()
    runs.run_task4(cfg, short_nominal)
    used, run = peak(lambda: runs.run_task4(cfg, short_nominal))
    assert run.mpc.steps_qp > 0  # bounds were active: condensed windows and the QP solver took their memory
    assert used <= limits.tracking_bytes(short_nominal.t.size, 25)


@pytest.mark.parametrize("solver", ["daqp", "auto"])
@pytest.mark.parametrize("H", [100, 300])
def test_the_mpcs_estimate_bounds_its_peak_on_long_horizons(H, solver, short_nominal):
    """The MPC's set-up and a QP (for DAQP a condensed block): what ``solver_MPC.memory_estimate`` bounds."""
    cfg = short_config(("mpc.horizon", H), ("mpc.solver", solver))
    lin = linearize(short_nominal)

    def build_and_solve():
        mpc, _ = runs.build_mpc(cfg, short_nominal, lin)
        mpc.solve_qp(0, np.array([0.3, 0.4, 0.4, 0.2]))
        return mpc

    used, mpc = peak(build_and_solve)
    assert len(mpc._windows) == (condense_block(H) if solver == "daqp" else 0)  # one block was condensed, or none
    assert used <= memory_estimate(short_nominal.steps, H, solver)
    if solver == "auto":  # the Riccati passes need no H x H matrix
        assert memory_estimate(short_nominal.steps, H, solver) < memory_estimate(short_nominal.steps, H, "daqp")


def test_the_trials_estimate_bounds_their_peak(short_nominal):
    cfg = short_config(("tracking.trials", 8))
    lin = linearize(short_nominal)
    items = trials.controllers(cfg, "task4", short_nominal, lin)
    used, _ = peak(lambda: trials.trials(cfg, short_nominal, items, log=lambda line: None, jobs=1))
    assert used <= limits.trials_bytes(short_nominal.t.size, 8) + limits.tracking_bytes(short_nominal.t.size, 25)


def test_the_largest_horizon_that_fits_is_exact():
    cfg = config.build([("mpc.horizon", 200_000, "--horizon")])
    budget = 24 * 2**30
    with pytest.raises(InputError, match=r"the MPC's 6099 windows of H = 200000 steps needs about .* [GT]iB") as raised:
        limits.check(cfg, ("task4",), available=budget)
    assert raised.value.field == "mpc.horizon" and cli.message(raised.value).startswith("--horizon: the MPC's")
    H = int(str(raised.value).rsplit("H = ", 1)[1])
    assert limits.tracking_bytes(6100, H) <= budget / 2 < limits.tracking_bytes(6100, H + 1)
    limits.check(config.DEFAULT, ("task1", "task1_compare", "task2", "task3", "task4", "task5"), available=budget)


def test_the_largest_horizon_T_and_trials_that_fit_are_exact():
    budget = 2**30
    for settings, field in (([("task2.T", 3000.0, "t")], "task2.T"), ([("tracking.trials", 5000, "t")],
                                                                         "tracking.trials")):
        cfg = config.build(settings)
        with pytest.raises(InputError) as raised:
            limits.check(cfg, ("task3",), available=budget)
        assert raised.value.field == field
        largest = float(str(raised.value).rsplit(" is ", 1)[1].split()[0])
        fits = config.build([(field, largest if field.endswith(".T") else int(largest), "t")])
        limits.check(fits, ("task3",), available=budget)  # the value named fits
    assert np.isclose(limits.samples(config.DEFAULT, "task3"), 6100)


def test_the_gif_frame_count_and_pixels_are_bounded():
    with pytest.raises(InputError, match="skip = 1 gives 100001 frames, more than the 20000 a GIF may have; the "
                                         "smallest skip is 6") as raised:
        limits.check(config.build([("task2.T", 500.0, "t"), ("animation.skip", 1, "t"), ("animation.fps", 10.0, "t")]),
                     ("task5",), available=2**40)
    assert raised.value.field == "animation.skip"
    with pytest.raises(InputError, match="the largest dpi for this size is 400"):
        config.build([("animation.size", (5.0, 5.0), "t"), ("animation.dpi", 401, "t")])


def test_a_long_mpc_horizon_is_said_to_take_minutes_before_it_starts():
    assert limits.mpc_time_warning(config.DEFAULT) is None  # 6099 steps at H = 25: well under a second
    assert limits.mpc_time_warning(config.build([("mpc.horizon", 100, "t")])) is None  # the studies' longest
    # the Riccati passes: linear in H (measured: 2.1 ms a step at H = 4000 for the LTV MPC, 4.5 ms for the NMPC)
    long = config.build([("mpc.horizon", 4000, "t"), ("task2.T", 5.0, "t")])
    for kind in ("ltv", "nonlinear"):
        per_stage = (limits.qp_step_seconds(4000, kind) - limits.qp_step_seconds(400, kind)) / 3600
        assert per_stage == pytest.approx(limits.qp_step_seconds(1600, kind) - limits.qp_step_seconds(1599, kind))
        assert 2e-3 < limits.qp_step_seconds(4000, kind) < 2e-2  # the measured step, with a margin for the load
    assert limits.mpc_time_warning(long) is None  # at most 4 s
    assert limits.mpc_time_warning(config.build([("mpc.kind", "nonlinear", "t")], base=long)) is None  # 10 s
    # the condensed QP by DAQP: H^3 (measured here: 885 of the 999 steps needed the QP, 0.20 s each, 185 s)
    slow = config.build([("mpc.horizon", 500, "t"), ("task2.T", 5.0, "t"), ("mpc.solver", "daqp", "t")])
    assert 0.15 < limits.qp_step_seconds(500, solver="daqp") < 0.35
    assert limits.worst_mpc_seconds(slow) == pytest.approx(999 * limits.qp_step_seconds(500, solver="daqp"))
    assert limits.mpc_time_warning(slow) == ("warning: with H = 500 a step with a bound active takes about 0.24 s: "
                                             "Task 4 may take up to 4 min")
    limits.check_mpc_time(slow, 300.0, "a front end")
    with pytest.raises(InputError) as raised:
        limits.check_mpc_time(slow, 60.0, "a front end")
    assert raised.value.field == "mpc.horizon" and "at most H = 315 steps at T = 5 s" in str(raised.value)


@pytest.mark.parametrize("kind", ["ltv", "nonlinear"])
def test_a_time_bound_and_the_memory_name_the_same_largest_horizon(kind):
    """With a front end's bound on the MPC's time, the memory's refusal and the time's name the same horizon,
    and that horizon passes both: never 'the largest that fits is 5525', then a refusal of 5525 for time."""
    budget, seconds = 24 * 2**30, 30.0
    base = config.build([("mpc.kind", kind, "t")])
    memory, both = limits.largest_horizon(base, None, budget), limits.largest_horizon(base, seconds, budget)
    assert 25 < both < memory  # the time is the tighter bound here
    named = []
    for H in (memory + 1, both + 1):  # refused for memory, then for time
        cfg = config.build([("mpc.horizon", H, "t")], base=base)
        with pytest.raises(InputError) as raised:
            limits.check(cfg, ("task4",), available=budget, mpc_time=(seconds, "the explorer"))
        assert raised.value.field == "mpc.horizon"
        named.append(int(str(raised.value).split("H = ")[-1 if H == memory + 1 else 1].split()[0].rstrip(",")))
    assert named == [both, both]
    limits.check(config.build([("mpc.horizon", both, "t")], base=base), ("task4",), available=budget,
                 mpc_time=(seconds, "the explorer"))
    assert limits.worst_mpc_seconds(config.build([("mpc.horizon", both, "t")], base=base)) <= seconds
