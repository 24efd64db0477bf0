"""The captions' numbers and words, on hand-made inputs whose answers are known: torque jumps, ringing, linear
convergence, Armijo's rejected better steps, bound intervals, thresholds with their numbers, the weight study."""

import math
import types

import numpy as np
import pytest

from flexlink.app import config
from flexlink.app.studies import Study
from flexlink.present import (
    case_plots,
    panels,
    report_mpc,
    report_trajectory,
    study_captions,
    trajectory_plots,
    weight_plots,
)


def trajectory_run(x, u, dt=0.01, x_ref=None):
    """A stand-in ``TrajectoryRun`` with the fields the captions read."""
    N = x.shape[0]
    result = types.SimpleNamespace(x=x, u=u, cost_history=np.array([10.0, 2.0]), descent_norm_history=np.array([1e-7]),
                                   iterations=1, cost=2.0, x_history=[x, x], armijo_trials=[], step_sizes=np.array([]),
                                   dJ_history=np.array([]))
    cost = types.SimpleNamespace(N=N, x_ref=x if x_ref is None else x_ref)
    return types.SimpleNamespace(result=result, t=np.arange(N) * dt, cost=cost, title="hand-made")


def test_the_torque_jump_and_the_ringing_are_read_where_they_are():
    t = np.arange(101) * 0.01
    u = np.where(t[:-1] < 0.5, 7.0, 22.4)[:100]
    x = np.zeros((101, 4))
    x[:, 1] = np.where(t > 0.6, 0.2 * np.exp(-(t - 0.6) * 10) * np.cos(40 * t), 0.0)
    run = trajectory_run(x, u)
    jump, before, after, when = report_trajectory.torque_jump(run)
    assert (jump, before, after) == pytest.approx((15.4, 7.0, 22.4)) and when == pytest.approx(0.5)
    amp, until = report_trajectory.ringing(x, t, 0.6, 1)
    swing = np.abs(x[:, 1] - x[-1, 1])  # about its final value
    assert amp == pytest.approx(swing[t >= 0.6].max())
    assert swing[t > until + 1e-9].max() <= 0.1 * amp < swing[np.isclose(t, until)][0]


def test_linear_convergence_is_the_constant_ratio_of_successive_gaps():
    costs = 5.0 + 3.0 * 0.05 ** np.arange(12)  # J - J* = 3 * 0.05^k: ratio 0.05
    costs[-1] = 5.0
    assert report_trajectory.convergence_ratio(costs) == pytest.approx(0.05, rel=1e-6)


def test_armijo_says_when_it_rejects_a_better_step():
    trials = np.array([[1.0, 20490.0], [0.7, 20974.0]])  # the full step is lower, but not by c gamma |dJ|
    assert trajectory_plots.better_rejected(trials, 0.7) == (1.0, 20490.0)
    assert trajectory_plots.better_rejected(np.array([[1.0, 9e5], [0.7, 2e4]]), 0.7) is None
    run = trajectory_run(np.zeros((3, 4)), np.zeros(2))
    run.result.armijo_trials = [trials]
    run.result.step_sizes, run.result.cost_history = np.array([0.7]), np.array([128778.0, 20974.0])
    run.result.dJ_history = np.array([-218558.0])
    text = report_trajectory.armijo_look(run, 0, 0.5)
    c_gamma_dJ = 0.5 * 1.0 * 218558.0
    assert "rejected" in text and f"{c_gamma_dJ:.4g}" in text and "rejects a better step" in text
    assert f"J(1) − J(0) = {20490.0 - 128778.0:.4g} > c dJ = {-0.5 * 218558.0:.4g}" in text
    assert report_trajectory.armijo_look(run, 3, 0.5) is None  # a line search that did not happen


def test_bound_intervals_split_the_lower_from_the_upper_and_short_ones_are_marked_wide():
    t = np.arange(100) * 0.005
    u = np.zeros(100)
    u[10:20], u[50:70] = -1.5, 15.0
    closed = types.SimpleNamespace(commanded=u, bound_active=lambda lo, hi: (np.abs(u - lo) < 1e-9)
                                   | (np.abs(u - hi) < 1e-9))
    lower, upper = case_plots.bound_intervals(closed, (-1.5, 15.0), t)
    assert lower == [(pytest.approx(0.05), pytest.approx(0.10))] and upper == [(pytest.approx(0.25),
                                                                               pytest.approx(0.35))]
    from flexlink.present.style import pyplot

    fig, ax = pyplot().subplots()
    panels.mark_active(ax, lower + upper, t_end=30.5)
    widths = [p.get_width() if hasattr(p, "get_width") else None for p in ax.patches]
    assert all(w is None or w >= panels.MARK_WIDTH * 30.5 - 1e-12 for w in widths)
    label = ax.get_legend_handles_labels()[1][0]
    assert "a bound is active on [0.05, 0.10] s, [0.25, 0.35] s, marked at least" in label
    pyplot().close(fig)


def test_the_mpc_horizon_caption_gives_each_label_with_its_number():
    rows = [(5, "Q", "not_settled", 0.93, 0.002032, math.nan, 1.0, 0),
            (10, "Q", "settled", 0.95, 4.1e-4, 20.5, 1.0, 40),
            (25, "cost-to-go", "settled", 1.1, 1.92e-7, 6.0, 1.0, 24)]
    study = Study("mpc_horizon", "t", ("H", "terminal", "status", "max |e|", "last 5 s", "settling [s]",
                                       "median step [us]", "QP steps"), rows, {}, True, 0.0)
    ((_, what, look),) = study_captions.mpc_horizon(study, config.DEFAULT)
    assert "not settled at H = 5 (0.00203)" in look and "settled at H = 10 (0.00041)" in look
    assert "threshold 0.001" in look


def test_the_step_times_sentence_is_marked_and_absent_without_cases():
    run = types.SimpleNamespace(cases=None)
    assert report_mpc.step_times(run) == ""
    closed = types.SimpleNamespace(step_time_s=np.full(10, 2e-5))
    runs = [types.SimpleNamespace(name="NMPC RTI", closed=closed)]
    cases = types.SimpleNamespace(scenarios=[types.SimpleNamespace(name="nmpc_4", label="4 × δ", runs=runs)])
    text = report_mpc.step_times(types.SimpleNamespace(cases=cases))
    assert text.startswith(report_mpc.STEP_TIMES) and "NMPC RTI 20 µs" in text


def test_the_weight_studys_caption_quotes_its_table():
    cols = ("set", "part", "weights", "controller", "T [s]", "status", "last 5 s", "peak |du| [N m]",
            "slowest mode [1/s]")
    rows = []
    for name, old, new in (("TV-LQR (Task 3)", 0.032, 1e-4), ("LTV MPC", 0.0018, 1.2e-4), ("NMPC RTI", 0.0019, 1.3e-4)):
        rows += [(2, "trackers", "Set 1's: Q = ..", name, 30.5, "not_settled", old, math.nan, 0.1),
                 (2, "trackers", "the set's: Q = diag(1, 10000, 5000, 1), R = 0.1", name, 30.5, "settled", new,
                  math.nan, 0.1)]
    rows += [(2, "horizon", "Set 1's", "TV-LQR (Task 3)", 45.0, "not_settled", 3e-3, math.nan, math.nan),
             (2, "horizon", "Set 1's", "LTV MPC", 45.0, "settled", 7e-5, math.nan, math.nan)]
    arrays = {"sets": np.array([2]), "set2_open_rate": np.array(0.175), "set2_grid_rate": np.array([0.15, 0.16])}
    ((_, _, look),) = weight_plots.caption(Study("weights", "t", cols, rows, arrays, True, 0.0), config.DEFAULT)
    assert "TV-LQR (Task 3) 3.2e-02 → 1.0e-04 (320x)" in look and "LTV MPC 1.8e-03 → 1.2e-04 (15x)" in look
    assert "the TV-LQR (Task 3) does not settle by T = 45 s and the LTV MPC settles from T = 45 s" in look
    assert "0.175 1/s without control and at most 0.16 1/s" in look
