"""The figures on hand-made data: every axis says its unit, every inset has its labels, the scales and marks
that the captions promise (J on a linear axis, markers on the log axis of the parameter sets, a saturation
zoom, a legend off the torque)."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from dynamics import PARAMETER_SETS
from flexlink.app import trials
from flexlink.app.studies import Study
from flexlink.loop.metrics import metrics
from flexlink.loop.nominal import Nominal
from flexlink.loop.simulate import Closed
from flexlink.present import case_plots, scenario_plots, study_plots, style, tracking_plots, trajectory_plots

N = 401
DT = 0.05
T = np.arange(N) * DT


def nominal():
    x = np.zeros((N, 4))
    x[:, 0] = np.clip((T - 5) / 5, 0, 1) * np.pi / 2
    x[:, 1] = -x[:, 0]
    return Nominal(T, x, np.clip((T[:-1] - 5) / 5, 0, 1) * 14.7, PARAMETER_SETS[1], DT)


def closed(nom, scale=1.0, lo=-1.5, hi=15.0, bounded=True):
    e = 0.3 * scale * np.exp(-T) * np.cos(3 * T)
    x = nom.x + e[:, None]
    u = nom.u + 20 * scale * np.exp(-T[:-1]) * np.cos(3 * T[:-1])
    if bounded:
        u = np.clip(u, lo, hi)
    return Closed(x, u, np.full(N - 1, 1e-5), np.zeros(N - 1, dtype=int), np.array(-1), u)


def axes_of(fig):
    """Every axes of ``fig``, the insets included."""
    out = []
    for ax in fig.axes:
        out.append(ax)
        out += [child for child in ax.child_axes]
    return list(dict.fromkeys(out))


def assert_units(fig, skip_x=()):
    """Every axis with data has a label with a unit in brackets ([-] for a pure number)."""
    for ax in axes_of(fig):
        if not ax.has_data():
            continue
        y = ax.get_ylabel()
        assert "[" in y and "]" in y, f"an axis without a unit: {y!r} in {fig.texts or fig._suptitle.get_text()}"
        x = ax.get_xlabel()
        if x and x not in skip_x:
            assert "[" in x and "]" in x, f"an x axis without a unit: {x!r}"


@pytest.fixture(autouse=True)
def close_all():
    yield
    style.pyplot().close("all")


def test_the_task_figures_label_every_axis_and_every_inset():
    nom = nominal()
    c = closed(nom)
    e = c.x - nom.x
    on = c.bound_active(-1.5, 15.0)
    intervals = tracking_plots.active_intervals(T[:-1], on)
    assert intervals  # the test's loop has a bound active
    for fig in (tracking_plots.error_figure(T, e, (0, 1), "positions", intervals=intervals),
                tracking_plots.error_figure(T, e, (2, 3), "velocities", intervals=intervals),
                tracking_plots._correction_figure(T, c.u - nom.u, nom.u, (-1.5, 15.0), intervals, "t"),
                trajectory_plots.cost_history([100.0, 10.0, 2.0, 1.5], "cost"),
                trajectory_plots.descent_norm([1.0, 1e-3, 1e-7], "norm", 1e-6)):
        assert_units(fig, skip_x=("iteration",))
    fig = tracking_plots._correction_figure(T, c.u - nom.u, nom.u, (-1.5, 15.0), intervals, "t")
    (zoom,) = fig.axes[0].child_axes
    assert zoom.get_xlabel() == style.TIME_LABEL and zoom.get_ylabel() == "Δu [N m]"


def test_the_scenario_figure_zooms_on_the_saturation_and_keeps_its_legend_off_the_torque():
    nom = nominal()
    runs = [("bounded", "mpc", closed(nom), nom.x), ("free", "tvlqr", closed(nom, bounded=False), nom.x)]
    fig = scenario_plots.scenario_figure(T, runs, "scenario", (-1.5, 15.0))
    torque = fig.axes[1]
    (zoom,) = torque.child_axes
    assert zoom.get_ylabel() == "τ [N m]" and zoom.get_xlim()[0] < 0.3 < zoom.get_xlim()[1]
    box = torque.get_legend().get_bbox_to_anchor().transformed(torque.transAxes.inverted())
    assert box.y1 <= 0.0  # below the axes
    assert_units(fig)


def test_the_study_figures_use_the_scales_their_data_need():
    T_grid = np.array([10.0, 20.0, 30.5, 40.0])
    horizon = Study("horizon", "horizon", (), [], {"T": T_grid, "J": np.array([7828, 5029, 4645, 5004.0]),
                                                   "J_per_s": np.array([782.8, 251.5, 152.3, 125.1]),
                                                   "peak_u": np.array([15.4, 15.0, 14.89, 14.89]),
                                                   "peak_dth1": np.array([1.2, 0.9, 0.65, 0.5])}, True, 0.0)
    fig = study_plots.horizon_study(horizon, 30.5, 15.0)
    assert fig.axes[0].get_yscale() == "linear" and fig.axes[1].get_yscale() == "log"  # J varies by less than 2x
    assert_units(fig)
    sets = Study("parameter_sets", "sets", (), [], {"set": np.array([1, 2, 3]),
                                                     "mpc_last": np.array([2e-7, 1e-4, 3e-4]),
                                                     "tvlqr_mpc_weights_last": np.array([2e-7, 1e-4, 3e-4]),
                                                     "tvlqr_last": np.array([5e-6, 1e-4, 2.7e-4]),
                                                     "mpc_active_s": np.array([0.12, 0.2, 0.4])}, True, 0.0)
    fig = study_plots.parameter_set_study(sets, 1e-3)
    assert fig.axes[0].get_yscale() == "log" and not fig.axes[0].patches  # markers on the log axis, no bars
    assert fig.axes[1].patches  # the time on a bound: bars on a linear axis


def scenario(nom, names, scale=1.0):
    runs = []
    for name, style_name in names:
        c = closed(nom, scale)
        runs.append(trials.ScenarioRun(name, style_name, c, metrics(nom, c, -1.5, 15.0), (-1.5, 15.0)))
    return trials.Scenario(f"{scale:g} × δ", f"nmpc_{scale:g}", runs)


def test_the_cases_figures_label_their_axes():
    nom = nominal()
    push = np.where((T[:-1] >= 5) & (T[:-1] < 5.5), 6.0, 0.0)
    s = scenario(nom, [("LTV MPC", "mpc"), ("TV-LQR, clipped", "clipped"), ("TV-LQR", "tvlqr")])
    s = s._replace(label="a push, as the transition starts", name="push")
    assert_units(case_plots.push_figure(nom, s, push, (-1.5, 15.0), 5.0))
    h = scenario(nom, [("LTV MPC, H = 5", "mpc"), ("LTV MPC, H = 25", "mpc"), ("LTV MPC, H = 100", "mpc")])
    assert_units(case_plots.horizons_figure(nom, h._replace(name="horizons"), (-1.5, 15.0), 5.0))
    fig = case_plots.nmpc_figure(nom, [scenario(nom, [("NMPC RTI", "nmpc"), ("LTV MPC", "mpc")], k) for k in (1, 4)],
                                 (-1.5, 15.0))
    assert_units(fig)
    assert any("settled" in t.get_text() or "not_settled" in t.get_text() for t in fig.axes[0].get_legend().texts)


def test_the_armijo_figure_says_when_c_rejects_a_better_step():
    gammas = np.linspace(0, 1, 11)
    J0, dJ = 128778.0, -218558.0
    J = J0 + dJ * gammas + 1.1e5 * gammas ** 2
    trials_ = np.array([[1.0, J[-1]], [0.7, J0 + dJ * 0.7 + 1.1e5 * 0.49]])
    fig = trajectory_plots.armijo(gammas, J, J0, dJ, 0.5, trials_, 0.7, "line search")
    title = fig.axes[0].get_title()
    assert "c = 0.5 rejects the better step" in title and f"{0.5 * abs(dJ):.4g}" in title
    assert_units(fig)
    plain = trajectory_plots.armijo(gammas, J, J0, dJ, 0.5, trials_[:1], 1.0, "accepted at once")
    assert "rejects" not in plain.axes[0].get_title()
