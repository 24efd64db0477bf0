"""The whole pipeline in its fast mode (short horizons, a small GIF), and its FAIL rows."""

import re

import numpy as np

import main_task4
import run_all
from flexlink import cli
from flexlink.app import config, pipeline, results_io
from flexlink.base.errors import NumericalError

FAST = config.build([(path, value, "--fast") for path, value, _ in run_all.FAST])


def summary_rows(text):
    table = text[text.index("case  "):]
    return {line.split("  ")[0].strip(): line for line in table.splitlines()[1:] if line.startswith("Task ")}


def test_fast_pipeline_runs_every_task_and_summarizes(tmp_path, capsys):
    out, res = tmp_path / "img", tmp_path / "res"
    assert run_all.main(["--fast", "--no-studies", "--out", str(out), "--results", str(res)]) == 0
    text = capsys.readouterr().out
    rows = summary_rows(text)
    assert sorted(rows) == ["Task 0, equilibria", "Task 1, T = 4 s (compare)", "Task 1, T = 6 s",
                            "Task 2, T = 10 s", "Task 3, TV-LQR", "Task 4, LTV MPC", "Task 5, animation"]
    assert all(re.search(r"  (ok|not settled) ", line) for line in rows.values()), rows
    assert "u_eq2 = 14.715 N m at th = [90, -90] deg" in rows["Task 0, equilibria"]
    table = text[text.index("case  "):text.index("\ntotal ")]
    wide = [line for line in table.splitlines() if len(line) > 100]
    assert not wide, wide
    assert re.search(r" \d+ QP$", rows["Task 4, LTV MPC"])
    assert "fallbacks" not in rows["Task 4, LTV MPC"]
    assert re.search(r"GIF \d+ frames of \d+ ms$", rows["Task 5, animation"])
    assert re.search(r"start with \S*REPORT-\w+\.md: every figure with its caption$", text.strip())  # where to begin
    written = list(out.glob("REPORT-*.md"))  # REPORT-<hash>.md for the --fast configuration, beside its figures
    assert len(written) == 1 and "wall [s]" not in written[0].read_text()  # no times in the report
    assert sorted(p.name for p in tmp_path.iterdir()) == ["img", "res"]  # nothing outside the folders named
    assert len(list(res.rglob("timings.json"))) == 1
    assert re.search(r"total [0-9.]+ s", text)
    # each task reused the one before: Tasks 3 and 4 track Task 2's optimum, Task 5 replays Task 3
    task2 = np.load(pipeline.result_path(FAST, "task2", res))
    for task, kind in (("task3", "tracking"), ("task4", "mpc")):
        data, reason = results_io.read(pipeline.result_path(FAST, task, res), kind, FAST.slice(task),
                                       results_io.content_fingerprint(task2))
        assert reason is None, reason
        np.testing.assert_array_equal(data["x_opt"], task2["x"])
    assert "recomputing" not in text
    assert (FAST.folder(out, "task5", "Task5") / "task5_animation.gif").exists()
    assert (FAST.folder(out, "task1_compare", "Task1_10s") / "cost.png").exists()


def test_a_failing_task_gets_a_fail_row_and_the_others_still_run(tmp_path, capsys, monkeypatch):
    def fails(*args, **kwargs):
        raise NumericalError("diverged", "Task 4's closed loop DIVERGED (made to fail by the test)")

    monkeypatch.setattr(main_task4, "run", fails)
    code = run_all.main(["--fast", "--no-gif", "--no-studies", "--no-plots", "--out", str(tmp_path / "img"),
                         "--results", str(tmp_path / "res")])
    rows = summary_rows(capsys.readouterr().out)
    assert code == 1
    assert "  FAIL  " in rows["Task 4"] and "made to fail by the test" in rows["Task 4"]
    assert re.search(r"  ok +\d", rows["Task 2, T = 10 s"]) and "Task 3, TV-LQR" in rows


def test_a_cross_field_mistake_exits_2_before_any_task(tmp_path, capsys):
    toml = tmp_path / "bad.toml"
    toml.write_text("[mpc]\nu_min = 20.0\n")  # above the default u_max of 15 N m
    code = cli.run(run_all.main, ["--fast", "--config", str(toml), "--out", str(tmp_path / "img"),
                                  "--results", str(tmp_path / "res")])
    captured = capsys.readouterr()
    assert code == 2 and "=== Task" not in captured.out
    assert captured.err.strip().endswith("u_min must be below u_max, got 20 >= 15 (the default u_max of these "
                                         "parameters)")
    assert not (tmp_path / "res").exists() or not list((tmp_path / "res").rglob("*.npz"))


def test_the_report_is_never_written_over_a_file_it_did_not_write_nor_outside_the_named_folders(tmp_path, capsys,
                                                                                                 no_solver):
    from conftest import cli_error

    out = tmp_path / "figs"
    out.mkdir()
    foreign = out / f"REPORT-{config.fingerprint(FAST.to_dict())[:8]}.md"
    foreign.write_text("# my notes\n")
    args = ["--fast", "--no-studies", "--no-gif", "--out", str(out), "--results", str(tmp_path / "res")]
    status, lines = cli_error(run_all.main, args, capsys)
    assert status == 2 and len(lines) == 1 and f"--out: {foreign} exists and was not written by run_all.py" in lines[0]
    assert foreign.read_text() == "# my notes\n" and not any((tmp_path / "res").iterdir())  # before computing
    mine = tmp_path / "notes.md"
    mine.write_text("# mine\n")
    status, lines = cli_error(run_all.main, args + ["--report", str(mine)], capsys)
    assert status == 2 and ": error: --report: " in lines[0] and mine.read_text() == "# mine\n"
    status, lines = cli_error(run_all.main, args + ["--report", str(tmp_path)], capsys)
    assert status == 2 and f"--report: {tmp_path} is a folder, not a file" in lines[0]
    status, lines = cli_error(run_all.main, args + ["--report", "/proc/flexlink-report.md"], capsys)
    assert status == 2 and ": error: --report: cannot write" in lines[0], lines


def test_a_report_of_the_default_images_folder_sits_beside_it():
    from flexlink.present import report

    assert report.report_path(config.DEFAULT, "images") == report.DEFAULT_OUT.parent / "REPORT.md"
    assert report.report_path(config.DEFAULT, "out/figs").as_posix() == "out/figs/REPORT.md"
    assert report.report_path(config.DEFAULT, ".").as_posix() == "REPORT.md"  # never the parent of --out
    assert report.report_path(FAST, "x", report="y/r.md").as_posix() == "y/r.md"
