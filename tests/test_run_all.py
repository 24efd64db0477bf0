"""The whole pipeline in its fast mode (short horizons, a small GIF)."""

import re

import numpy as np

import results_io
import run_all


def test_fast_pipeline_runs_every_task_and_summarizes(tmp_path, capsys):
    out, res = tmp_path / "img", tmp_path / "res"
    assert run_all.main(["--fast", "--out", str(out), "--results", str(res)]) == 0
    text = capsys.readouterr().out
    table = text[text.index("task  status"):]
    rows = {line.split()[0]: line for line in table.splitlines()[1:] if re.match(r"^[0-5] ", line)}
    assert sorted(rows) == ["0", "1", "2", "3", "4", "5"]
    assert all(line.split()[1] == "ok" for line in rows.values()), table
    assert "u_eq2 = 14.715 N m" in rows["0"]
    assert "MPC median step" in rows["4"] and "fallbacks 0" in rows["4"]
    assert re.search(r"GIF [0-9.]+ MB, \d+ frames", rows["5"])
    assert re.search(r"total [0-9.]+ s", table)
    # each task reused the one before: Tasks 3 and 4 track Task 2's optimum, Task 5 replays Task 3
    task2, _ = results_io.load(res / "task2.npz", results_io.TRAJECTORY_KEYS)
    task3, _ = results_io.load(res / "task3.npz", results_io.TRACKING_KEYS)
    task4, _ = results_io.load(res / "task4.npz", results_io.MPC_KEYS)
    np.testing.assert_array_equal(task3["x_opt"], task2["x"])
    np.testing.assert_array_equal(task4["x_opt"], task2["x"])
    assert "rerunning" not in text and text.count("recomputing") == 0
    assert (out / "Task5" / "task5_animation.gif").exists() and (out / "Task1_10s" / "cost.png").exists()
