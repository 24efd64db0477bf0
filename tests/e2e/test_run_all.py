"""The whole pipeline in its fast mode (short horizons, a small GIF), and its FAIL rows."""

import contextlib
import io
import re
import types

import numpy as np
import pytest

import main_task4
import run_all
from flexlink import cli
from flexlink.app import config, pipeline, results_io
from flexlink.base.errors import NumericalError

FAST = config.build([(path, value, "--fast") for path, value, _ in run_all.FAST])
pytestmark = pytest.mark.xdist_group("fast-pipeline")  # one worker: the fast run below is made once


def summary_rows(text):
    table = text[text.index("case  "):]
    return {line.split("  ")[0].strip(): line for line in table.splitlines()[1:] if line.startswith("Task ")}


@pytest.fixture(scope="module")
def fast(tmp_path_factory):
    """One ``run_all.py --fast --no-studies`` that the tests of this module read: its printed text, its folders
    and its report."""
    tmp = tmp_path_factory.mktemp("fast")
    out, res = tmp / "img", tmp / "res"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = run_all.main(["--fast", "--no-studies", "--out", str(out), "--results", str(res)])
    reports = list(out.glob("REPORT-*.md"))  # REPORT-<hash>.md for the --fast configuration, beside its figures
    return types.SimpleNamespace(code=code, text=printed.getvalue(), out=out, res=res, reports=reports,
                                 report=reports[0].read_text() if reports else "")


def test_fast_pipeline_runs_every_task_and_summarizes(fast):
    assert fast.code == 0
    text, out, res = fast.text, fast.out, fast.res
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
    assert len(fast.reports) == 1 and "wall [s]" not in fast.report  # no times in the report's summary
    assert "The course report's M11" not in text  # the comparison with the course report is the defaults' only
    assert sorted(p.name for p in fast.out.parent.iterdir()) == ["img", "res"]  # nothing outside the folders named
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
    for name in ("bounds_push", "bounds_horizons", "nmpc", "mpc_vs_tvlqr"):
        assert (FAST.folder(out, "task4", "Task4") / f"{name}.png").stat().st_size > 10_000, name


def caption(report, label):
    """The caption text of ``**label**`` (e.g. "Figure 2.4") in ``report``."""
    match = re.search(re.escape(f"**{label}**") + r": (.*)", report)
    assert match, label
    return match.group(1)


def number(text, before):
    """The number that follows ``before`` in ``text``."""
    match = re.search(re.escape(before) + r" ?(-?[0-9.]+(?:e[-+]?[0-9]+)?)", text)
    assert match, (before, text[:200])
    return float(match.group(1))


def close(value, want, digits=3):
    """``value`` printed with ``digits`` significant digits is ``want``'s."""
    return float(f"{want:.{digits}g}") == pytest.approx(value, rel=1e-9, abs=1e-300)


def test_the_trajectory_captions_quote_their_result_files(fast):
    for label, file, words in (("Figure 2.4", "task1", "peak |dθ₁/dt| ="), ("Figure 2.3", "task1_T10",
                                                                             "peak |dθ₁/dt| ="),
                               ("Figure 3.2", "task2", "dθ₁/dt peaks at")):
        data = np.load(next(fast.res.rglob(f"{file}.npz")))
        text = caption(fast.report, label)
        assert close(number(text, words), np.abs(data["x"][:, 2]).max()), (label, text)
    data = np.load(next(fast.res.rglob("task1.npz")))
    text = caption(fast.report, "Figure 2.2")  # the torque's jump at the step
    jump = np.abs(np.diff(data["u"])).max()
    assert close(number(text, "it jumps by"), jump)
    text = caption(fast.report, "Figure 2.10")
    assert close(number(text, "J* ="), data["cost_history"][-1], 12)
    assert f"{len(data['cost_history']) - 1} iterations" in text
    for k, label in ((0, "Figure 2.14"), (1, "Figure 2.16")):
        text = caption(fast.report, label)
        assert close(number(text, "; J(0) ="), data["cost_history"][k], 6)
        assert close(number(text, ", dJ ="), data["dJ_history"][k])
        assert close(number(text, "> c dJ ="), 0.5 * data["dJ_history"][k], 4)  # Armijo's c = 0.5
        assert close(number(text, "accepted γ ="), data["step_sizes"][k], 4)


def test_the_tracking_captions_quote_their_result_files(fast):
    t3 = np.load(next(fast.res.rglob("task3.npz")))
    du = np.abs(t3["u"] - t3["u_opt"])
    assert close(number(caption(fast.report, "Figure 4.5"), "its peak is"), du.max())
    t4 = np.load(next(fast.res.rglob("task4.npz")))
    free = t4["u_tvlqr"]
    lo, hi = float(t4["u_min"]), float(t4["u_max"])
    violation = max(0.0, free.max() - hi, lo - free.min())
    assert close(number(fast.report, "the unbounded TV-LQR leaves the bounds by"), violation)
    gap = np.abs(t4["u_cmd"] - t4["u_clipped"]).max()  # the MPC against the clipped TV-LQR
    assert close(number(fast.report, "the clipped TV-LQR's torque differs from the MPC's by at most"), gap, 2)


def test_the_task4_cases_captions_quote_their_result_file(fast):
    data = np.load(next(fast.res.rglob("task4_cases.npz")))
    lo, hi = data["bounds"]
    dt = float(FAST.dt)
    u = data["push_0_u_cmd"]
    on_lo = np.count_nonzero(np.abs(u - lo) <= 1e-9) * dt
    on_hi = np.count_nonzero(np.abs(u - hi) <= 1e-9) * dt
    text = fast.report[fast.report.index("both bounds at work:"):]
    assert close(number(text, "the MPC sits on u_min for"), on_lo, 2) or f"{on_lo:.2f}" in text
    assert f"on u_max for {on_hi:.2f} s" in text
    assert close(number(text, "the unbounded TV-LQR brakes down to"), data["push_2_u_cmd"].min())
    h = fast.report[fast.report.index("the horizons give the same torque"):]
    ref = data["horizons_2_u_cmd"]
    for j, H in ((0, 5), (1, 25)):
        shown = float(re.search(r"([0-9.e-]+) N m \(H = " + str(H) + r"\)", h).group(1))
        assert close(shown, np.abs(data[f"horizons_{j}_u_cmd"] - ref).max(), 2)
    for name in data["nmpc_4_names"]:
        assert f"{name} " in fast.report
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
