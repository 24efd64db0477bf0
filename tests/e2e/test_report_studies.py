"""REPORT.md, the studies, the figure formats and the progress line."""

import io
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

import main_studies
import main_task2
from flexlink.app import config, results_io
from flexlink.present import console

ROOT = pathlib.Path(__file__).resolve().parents[2]
DEFAULT_FOLDERS = ("Task1", "Task1_10s", "Task2", "Task3", "Task4", "Task5", "Studies")


def links(markdown):
    return re.findall(r"!?\[[^\]]*\]\(([^)]+)\)", markdown)


def test_committed_report_links_every_default_figure_and_every_link_resolves():
    report = (ROOT / "REPORT.md").read_text()
    targets = links(report)
    for target in targets:
        assert not target.startswith(("http", "/")), target  # relative links only
        assert (ROOT / target).exists(), f"REPORT.md links a missing file: {target}"
    figures = {p.relative_to(ROOT).as_posix() for folder in DEFAULT_FOLDERS
               for p in (ROOT / "images" / folder).glob("*.png")}
    assert figures and figures <= set(targets), sorted(figures - set(targets))
    assert "images/Task5/task5_animation.gif" in targets
    for number in ("2.1", "2.18", "3.1", "3.9", "4.1", "4.5", "5.1", "5.4", "6.1", "6.3", "7.1", "7.9"):
        assert f"**Figure {number}**" in report, number
    captions = re.findall(r"!\[[^\]]*\]\(([^)]+)\)\n\n\*\*(Figure [\d.]+|Extra figure)\*\*", report)
    assert len(captions) == report.count("**Figure ") + report.count("**Extra figure**")  # each under its image
    assert all((ROOT / path).is_file() for path, _ in captions)
    assert "<" not in re.sub(r"```.*?```", "", report, flags=re.S)  # no HTML a repository page strips
    for name in ("Python", "NumPy", "CasADi", "SymPy"):
        assert f"- {name}: " in report
    # no file that a clone lacks: every path the text names is in the repository
    tracked = set(subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split())
    named = set(re.findall(r"`((?:[\w.-]+/)*[\w.-]+\.(?:py|md|toml|txt|json|npz))`", report))
    produced = {"task1.npz", "task1_T10.npz", "task2.npz", "task3.npz", "task4.npz", "task4_cases.npz"}
    assert all(p in tracked or p in produced for p in named), sorted(p for p in named if p not in tracked | produced)
    assert "timings.json" not in report
    for section in ("## Task 0", "## Task 1", "## Task 2", "## Task 3", "## Task 4", "## Task 5"):
        part = report[report.index(section):]
        part = part[: part.index("\n## ", 1)]
        assert "### Method" in part and "### Discussion" in part, section
    assert "## Conclusions" in report


PARTS = {  # the six studies in two runs, so that two workers share them
    "trajectory": (("horizon", "hessians", "mpc_horizon", "parameter_sets", "weights"),
                   ("horizon", "hessians", "mpc_horizon", "parameter_sets", "weights")),
    "loops": (("robustness", "attraction"), ("robustness", "scenario_pulse", "scenario_mass_mismatch",
                                             "scenario_noise", "attraction")),
}


def quick_studies(tmp_path, part):
    """``main_studies --quick --T 10`` on one of ``PARTS``: the folder of its result files and its printed
    ``(stdout, stderr lines)``, after checking that each of its figures and result files is there."""
    names, figures = PARTS[part]
    out, res = tmp_path / "img", tmp_path / "res"
    assert main_studies.main(["--quick", "--T", "10", "--only", ",".join(names), "--out", str(out),
                              "--results", str(res)]) == 0
    cfg = config.build([("task2.T", 10.0, "test")])
    for name in figures:
        assert (cfg.folder(out, "all", "Studies") / f"{name}.png").stat().st_size > 10_000, name
    folder = cfg.folder(res, "all", "studies")
    for name in names:
        data, reason = results_io.read(folder / f"{name}.npz", "study", cfg.to_dict())
        assert reason is None, reason
        assert str(data["status"]) == "ok" and "\n" in str(data["table"])
    return folder, names


def test_the_trajectory_studies_on_reduced_grids_write_their_figures_and_result_files(tmp_path, capsys):
    folder, names = quick_studies(tmp_path, "trajectory")
    captured = capsys.readouterr()
    err = captured.err.splitlines()  # stderr is no terminal here: the lines of a pipe
    for k, pct in ((1, 20), (2, 40), (5, 100)):
        assert any(re.match(rf"studies: {k}/5 \({pct} %\) after [\d.]+ s: \w+ done", line) for line in err), err
    hessians = np.load(folder / "hessians.npz")
    assert hessians["exact_norm"][-1] < 1e-10 and len(hessians["exact_norm"]) < len(hessians["gauss-newton_norm"])
    assert "IPOPT (exact Hessian)  Solve_Succeeded" in captured.out
    weights = np.load(folder / "weights.npz")  # --quick: Set 2 only, no longer horizons
    assert list(weights["sets"]) == [2] and len(weights["set2_grid_last"]) == len(weights["grid_R"]) == 16
    assert "the set's: Q = diag(1, 10000, 5000, 1), R = 0.1" in str(weights["table"])


def test_the_closed_loop_studies_on_reduced_grids_write_their_figures_and_result_files(tmp_path, capsys):
    folder, _ = quick_studies(tmp_path, "loops")
    err = capsys.readouterr().err.splitlines()
    for name in ("robustness: trials of the TV-LQR done", "attraction: NMPC SQP 20 done, 2 loops"):
        assert any(line.startswith("  " + name) for line in err), err
    for k, pct in ((1, 50), (2, 100)):
        assert any(re.match(rf"studies: {k}/2 \({pct} %\) after [\d.]+ s: \w+ done", line) for line in err), err
    attraction = np.load(folder / "attraction.npz")
    assert list(attraction["labels"]) == ["TV-LQR", "LTV MPC", "NMPC RTI", "NMPC SQP 20"]
    assert attraction["sqp_status"].shape == (2,) and attraction["rti_status"].shape == (2 + 5,)
    assert set(attraction["rti_status"]) <= {"settled", "not_settled", "lost", "diverged"}


def test_a_bad_study_name_exits_2(tmp_path, capsys):
    from conftest import cli_error

    status, lines = cli_error(main_studies.main, ["--only", "horizon,colours", "--results", str(tmp_path)], capsys)
    assert status == 2 and len(lines) == 1 and "--only must name studies of horizon" in lines[0]


def test_pdf_and_svg_figures_are_valid_files(tmp_path):
    assert main_task2.main(["--T", "3", "--format", "pdf,svg", "--dpi", "80", "--out", str(tmp_path / "img"),
                            "--results", str(tmp_path / "res")]) == 0
    folder = config.build([("task2.T", 3.0, "t")]).folder(tmp_path / "img", "task2", "Task2")
    pdfs, svgs = sorted(folder.glob("*.pdf")), sorted(folder.glob("*.svg"))
    assert len(pdfs) == len(svgs) == 9 and not list(folder.glob("*.png"))
    assert all(p.read_bytes()[:5] == b"%PDF-" for p in pdfs)
    assert all(p.read_bytes()[:200].lstrip().startswith((b"<?xml", b"<svg")) for p in svgs)


def test_progress_is_silent_off_a_terminal_and_draws_on_one():
    quiet = io.StringIO()
    with console.Progress("trials", 3, stream=quiet) as bar:
        for _ in range(3):
            bar.update()
    assert quiet.getvalue() == ""
    loud = io.StringIO()
    with console.Progress("trials", 3, stream=loud, force=True, min_interval=0) as bar:
        for _ in range(3):
            bar.update()
    text = loud.getvalue()
    assert "\r" in text and "3/3 100 %" in text and text.endswith("\n")
    assert all(len(part) <= 101 for part in text.split("\r"))


def test_a_long_loop_prints_a_line_per_tenth_and_its_notes_off_a_terminal():
    piped = io.StringIO()
    with console.Progress("studies", 20, stream=piped, milestones=True) as bar:
        bar.note("  robustness: half of it")
        for k in range(20):
            bar.update(note=f"case {k}")
    lines = piped.getvalue().splitlines()
    assert lines[0] == "  robustness: half of it" and len(lines) == 11 and "\r" not in piped.getvalue()
    assert [line.split(" after ")[0] for line in lines[1:]] == [f"studies: {2 * k}/20 ({10 * k} %)"
                                                                for k in range(1, 11)]
    assert lines[-1].endswith(": case 19")


def test_studies_without_plots_write_no_image(tmp_path):
    out, res = tmp_path / "img", tmp_path / "res"
    assert main_studies.main(["--quick", "--T", "10", "--only", "horizon", "--no-plots",
                              "--out", str(out), "--results", str(res)]) == 0
    assert not out.exists() or not [p for p in out.rglob("*") if p.is_file()]
    assert list(res.rglob("horizon.npz"))


def test_a_script_piped_to_a_file_prints_no_progress(tmp_path):
    proc = subprocess.run([sys.executable, "main_task3.py", "--T", "3", "--trials", "10", "--no-plots",
                           "--results", str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stdout + proc.stderr and "trials" not in proc.stderr
    assert "TV-LQR: success" in proc.stdout


@pytest.mark.slow
def test_two_runs_of_the_pipeline_on_a_clean_clone_leave_git_status_clean(tmp_path):
    """The committed figures, GIF and REPORT.md are what the code writes, byte for byte, on every run."""
    from flexlink.present.report_mpc import STEP_TIMES

    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    for _ in range(2):
        done = subprocess.run([sys.executable, "run_all.py"], cwd=clone, capture_output=True, text=True)
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        status = subprocess.run(["git", "status", "--porcelain"], cwd=clone, capture_output=True, text=True).stdout
        assert status in ("", " M REPORT.md\n"), status
        diff = subprocess.run(["git", "diff", "-U0", "REPORT.md"], cwd=clone, capture_output=True, text=True).stdout
        changed = [line for line in diff.splitlines() if line[:1] in "+-" and not line.startswith(("+++", "---"))]
        assert all(STEP_TIMES in line for line in changed), changed  # the measured times, and nothing else


def test_no_studies_keeps_the_reports_studies_section(tmp_path):
    report = tmp_path / "REPORT.md"
    text = (ROOT / "REPORT.md").read_text()
    report.write_text(text)
    from flexlink.present import report as report_mod

    kept = report_mod._kept_studies(report)
    section = text[text.index(report_mod.STUDIES):]
    section = section[: section.find("\n## ", 1) + 1]
    assert kept and kept[0].rstrip("\n") == section.rstrip("\n")


@pytest.mark.parametrize("script", ["main_task1", "main_task2", "main_task3", "main_task4", "main_task5",
                                    "main_studies", "run_all", "explore"])
def test_help_shows_plain_placeholders(script, capsys):
    import importlib

    with pytest.raises(SystemExit) as stop:
        importlib.import_module(script).main(["--help"])
    out = capsys.readouterr().out
    assert stop.value.code == 0 and "CFG_" not in out and "usage:" in out
