"""Results know the code that made them: a changed module recomputes exactly the results that run it."""

import json
import shutil
import sys

import pytest

from conftest import short_config
from flexlink.app import code_version, pipeline, runs


@pytest.fixture
def changed_module(monkeypatch):
    """``change(name)``: from now on the source of module ``name`` hashes differently (as after an edit)."""
    real = code_version.source_hash

    def change(name):
        path = code_version.modules("mpc").get(name) or code_version.modules("trajectory")[name]
        monkeypatch.setattr(code_version, "source_hash", lambda p: "edited" if p == path else real(p))

    return change


def test_a_controllers_code_changed_recomputes_task4_and_says_why_and_reuses_task2(short_results, tmp_path,
                                                                                     changed_module):
    results = tmp_path / "results"
    shutil.copytree(short_results, results)
    cfg = short_config()
    first = []
    pipeline.ensure_tracking(cfg, "task3", results, log=first.append)
    pipeline.ensure_tracking(cfg, "task4", results, log=first.append)
    assert [line.split(" (")[0] for line in first] == ["computing Task 3's closed loop",
                                                       "computing Task 4's closed loop"], first
    again = []
    pipeline.ensure_tracking(cfg, "task4", results, log=again.append)
    assert again == []  # the same code: read back
    changed_module("solver_MPC")
    lines = []
    pipeline.ensure_tracking(cfg, "task4", results, log=lines.append)
    pipeline.ensure_tracking(cfg, "task3", results, log=lines.append)
    # Task 2 and Task 3 reused, Task 4 recomputed
    assert len(lines) == 1 and lines[0].startswith("recomputing Task 4's closed loop: "), lines
    assert lines[0].endswith("the code of solver_MPC changed since it was computed"), lines


def test_newtons_code_changed_recomputes_task2_and_keeps_what_was_computed_from_the_same_numbers(short_results,
                                                                                                tmp_path,
                                                                           changed_module):
    results = tmp_path / "results"
    shutil.copytree(short_results, results)
    cfg = short_config()
    pipeline.ensure_tracking(cfg, "task3", results, log=lambda line: None)
    changed_module("flexlink.solvers.newton")
    lines = []
    pipeline.ensure_tracking(cfg, "task3", results, log=lines.append)
    assert lines[0] == (f"recomputing Task 2's optimum: {pipeline.result_path(cfg, 'task2', results)}: the code of "
                        "flexlink.solvers.newton changed since it was computed"), lines
    # the same numbers again (only the times differ): what was computed from Task 2 stays valid
    assert len(lines) == 1, lines


def test_a_package_version_is_part_of_the_record():
    stored = json.loads(code_version.record_json("trajectory"))
    assert code_version.changed(json.dumps(stored), "trajectory") is None
    stored["packages"]["casadi"] = "0.0.1"
    assert code_version.changed(json.dumps(stored), "trajectory").startswith("was computed with casadi 0.0.1, not ")
    assert code_version.changed("{}", "trajectory") == "stores no readable record of its code"


def test_the_record_follows_the_imports_and_never_the_layers_above_app():
    trajectory, mpc = code_version.modules("trajectory"), code_version.modules("mpc")
    assert {"dynamics", "flexlink.solvers.newton", "flexlink.base.fastcall", "cost"} <= set(trajectory)
    assert "solver_MPC" not in trajectory and "flexlink.app.runs" not in trajectory
    assert {"solver_MPC", "flexlink.solvers.nmpc", "flexlink.loop.simulate"} <= set(mpc)
    for kind in code_version.ROOTS:
        above = [m for m in code_version.modules(kind)
                 if m.startswith(("flexlink.present", "flexlink.cli", "flexlink.explorer"))]
        assert above == [], (kind, above)


def test_what_task3_does_not_follow_is_code_that_task3_never_runs(short_nominal):
    # NOT_RUN leaves modules out of Task 3's record: none of their functions may run in Task 3's closed loop
    skipped = {code_version._origin(name) for name in code_version.NOT_RUN["tracking"]}
    ran = set()

    def profile(frame, event, arg):
        if event == "call":
            ran.add(frame.f_code.co_filename)

    sys.setprofile(profile)
    try:
        run = runs.run_task3(short_config(), short_nominal)
    finally:
        sys.setprofile(None)
    assert run.metrics.status in ("settled", "not_settled")
    assert code_version._origin("flexlink.loop.simulate") in ran  # the profile sees the project's functions
    assert not skipped & ran, skipped & ran
