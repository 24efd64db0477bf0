"""The studies take the loops the tasks of the run have solved from their result files, and their numbers are
those of the loops computed again."""

import math
import shutil

import numpy as np
import pytest

from conftest import short_config
from flexlink.app import pipeline, studies


@pytest.fixture(scope="module")
def roots(tmp_path_factory, short_results):
    """A results root with the run's Tasks 3 and 4 (``with_tasks``), and one with Task 2's optimum only."""
    cfg = short_config()
    with_tasks = tmp_path_factory.mktemp("with-tasks")
    shutil.copytree(short_results, with_tasks, dirs_exist_ok=True)
    nominal = pipeline.ensure_nominal(cfg, with_tasks, log=lambda line: None)
    for task in ("task3", "task4"):
        pipeline.compute_tracking(cfg, task, with_tasks, nominal)
    only_task2 = tmp_path_factory.mktemp("only-task2")
    shutil.copytree(short_results, only_task2, dirs_exist_ok=True)
    return cfg, with_tasks, only_task2


def same(a, b):
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def test_mpc_horizon_takes_task4s_loop_from_its_file(roots):
    cfg, with_tasks, only_task2 = roots
    read = studies.mpc_horizon(cfg, with_tasks, grid=(cfg.mpc.horizon,), jobs=1)
    computed = studies.mpc_horizon(cfg, only_task2, grid=(cfg.mpc.horizon,), jobs=1)
    assert [row[:2] for row in read.rows] == [(cfg.mpc.horizon, term) for term in ("cost-to-go", "Q", "dare")]
    for a, b in zip(read.rows, computed.rows):
        assert all(same(x, y) for i, (x, y) in enumerate(zip(a, b)) if i != 6), (a, b)  # 6: the step time
    with np.load(pipeline.result_path(cfg, "task4", with_tasks)) as data:  # read: Task 4's own step times
        assert read.rows[0][6] == float(np.median(data["qp_time_s"]) * 1e6)


def test_parameter_sets_take_the_runs_loops_from_its_files(roots):
    cfg, with_tasks, only_task2 = roots
    read = studies.parameter_sets(cfg, with_tasks, sets=(1,), jobs=1)
    computed = studies.parameter_sets(cfg, only_task2, sets=(1,), jobs=1)
    assert [row[2] for row in read.rows] == ["TV-LQR (Task 3)", "MPC, terminal cost-to-go", "TV-LQR, MPC weights",
                                             "MPC, terminal Q", "MPC, terminal dare"]
    for a, b in zip(read.rows, computed.rows):
        assert all(same(x, y) for x, y in zip(a, b)), (a, b)
    assert read.table() == computed.table()
    nominal = pipeline.ensure_nominal(cfg, with_tasks, log=lambda line: None)
    assert sorted(studies._saved_loops(cfg, with_tasks, nominal)) == ["comparison", "cost-to-go", "task3"]
    assert studies._saved_loops(cfg, only_task2, nominal) == {}


def test_the_horizon_study_takes_task2s_optimum_from_its_file(roots, monkeypatch):
    cfg, with_tasks, _ = roots
    solved = []
    original = studies.optimal_trajectory.solve
    monkeypatch.setattr(studies.optimal_trajectory, "solve", lambda c, task: solved.append(c.task2.T) or
                        original(c, task))
    study = studies.horizon(cfg, grid=(5.0, cfg.task2.T), results_root=with_tasks)
    assert solved == [5.0]  # the run's own horizon was read
    assert study.rows[1][1] == "converged" and study.arrays["T"].tolist() == [5.0, cfg.task2.T]


def test_the_reports_tables_leave_out_the_columns_of_times():
    study = studies.Study("s", "a study", ("case", "J", "time [s]"), [("a", 1.5, 0.25), ("b|c", 2.0, 0.5)], {},
                          True, 1.0, timed=("time [s]",))
    assert study.markdown().splitlines() == ["| case | J |", "|---|---|", "| a | 1.5 |", "| b\\|c | 2 |"]
    assert "time [s]" in study.table() and "0.25" in study.table()  # the console keeps them
    assert "time [s]" not in study.table(times=False) and "0.25" in study.markdown(times=True)
