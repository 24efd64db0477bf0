"""Smoke tests of main_task1.py and main_task2.py, their result files and command lines."""

import subprocess
import sys

import numpy as np
import pytest

import main_task1
import main_task2
from conftest import cli_error
from flexlink.app import config, pipeline, results_io

FIGURES = ["optimal_positions_torque", "optimal_velocities", "evolution_positions_torque", "evolution_velocities",
           "cost", "descent_norm"]


def test_smoke_main_task1_writes_figures_and_results(tmp_path, capsys):
    args = ["--T", "3", "--T-compare", "2", "--out", str(tmp_path / "img"), "--results", str(tmp_path / "res")]
    assert main_task1.main(args) == 0
    cfg = config.build([("task1.T", 3.0, "t"), ("task1_compare.T", 2.0, "t")])
    for task, folder in (("task1", "Task1"), ("task1_compare", "Task1_10s")):
        for name in FIGURES + [f"armijo_iter{k}" for k in (0, 1, 5)]:
            path = cfg.folder(tmp_path / "img", task, folder) / f"{name}.png"
            assert path.stat().st_size > 10_000, (task, name)
    main = pipeline.result_path(cfg, "task1", tmp_path / "res")
    assert main.parent.name == "T-3"  # a non-default horizon writes into its own sub-folder
    data, reason = results_io.read(main, "trajectory", cfg.slice("task1"))
    assert reason is None
    assert data["x"].shape == (600, 4) and data["u"].shape == (599,) and data["t"][-1] == pytest.approx(2.995)
    assert bool(data["converged"]) and data["descent_norm_history"][-1] <= 1e-6
    np.testing.assert_allclose(data["params"], [1, 1, 1, 1, 0.5, 0.5, 0.33, 0.33, 1, 1, 0.5, 9.81])
    data10, reason = results_io.read(pipeline.result_path(cfg, "task1_compare", tmp_path / "res"), "trajectory",
                                     cfg.slice("task1_compare"))
    assert reason is None and data10["R"][0, 0] == 0.1 and data10["Q"][2, 2] == 0.1
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("task1 config ") and "task1.T=3" in out.splitlines()[0]
    assert "wrote 20 files:" in out  # 2 result files and 18 figures, each listed
    assert all(len(line) <= 100 for line in out.splitlines() if not line.startswith("  "))


def test_smoke_main_task2_without_plots(tmp_path, capsys):
    args = ["--no-plots", "--hessian", "exact", "--out", str(tmp_path / "img"), "--results", str(tmp_path / "res")]
    assert main_task2.main(args) == 0
    assert not (tmp_path / "img").exists()
    cfg = config.build([("newton.hessian", "exact", "t")])
    data, reason = results_io.read(pipeline.result_path(cfg, "task2", tmp_path / "res"), "trajectory",
                                   cfg.slice("task2"))
    assert reason is None and str(data["hessian"]) == "exact"
    out = capsys.readouterr().out
    assert "iteration  0: J = " in out and "Task 2, T = 30.5 s (hessian = exact): converged" in out


def test_console_and_figures_count_iterations_from_zero(tmp_path, capsys):
    assert main_task2.main(["--T", "3", "--no-plots", "--results", str(tmp_path)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("iteration")]
    data, _ = results_io.read(pipeline.result_path(config.build([("task2.T", 3.0, "t")]), "task2", tmp_path),
                              "trajectory", config.build([("task2.T", 3.0, "t")]).slice("task2"))
    # one line per iterate 0 .. K, the last one saying that it converged; as cost.png plots them
    assert len(lines) == len(data["cost_history"]) and lines[0].startswith("iteration  0: J = ")
    assert "converged" in lines[-1] and f"{data['cost_history'][0]:.10e}" in lines[0]


def test_a_run_that_does_not_converge_exits_1_with_its_status(tmp_path, capsys):
    status, lines = cli_error(main_task2.main, ["--max-iter", "2", "--no-plots", "--results", str(tmp_path)], capsys)
    assert status == 1
    assert len(lines) == 1 and ": failed: max_iter: Task 2, T = 30.5 s (max-iter = 2): " in lines[0]
    assert "after 2 iterations" in lines[0]
    # the result of the failed run is written, with its status, and is never taken for a nominal
    cfg = config.build([("newton.max_iter", 2, "t")])
    path = pipeline.result_path(cfg, "task2", tmp_path)
    assert results_io.read(path, "trajectory", cfg.slice("task2")).reason.endswith("holds a run with status max_iter")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--set", "4"], "--set: set must be one of 1, 2, 3, got 4"),
        (["--dt", "-0.01"], "--dt: dt must be > 0, got -0.01"),
        (["--T", "nan"], "argument --T: --T must be finite, got 'nan'"),
        (["--max-iter", "x"], "argument --max-iter: --max-iter must be an integer, got 'x'"),
        (["--tol", "0"], "--tol: newton.tol must be > 0, got 0.0"),
        (["--hessian", "bfgs"], "--hessian: newton.hessian must be one of gauss-newton, exact, got 'bfgs'"),
        (["--T", "0.001", "--no-plots"], "T must hold at least two samples of dt = 0.005 s, got T = 0.001"),
        (["--Q", "1,2,-3,4"], "[2] must be >= 0, got -3.0"),
        (["--R", "0"], ".R must be > 0, got 0.0"),
        (["--Q", "1,2,3"], "argument --Q: --Q must be 4 finite numbers a,b,c,d, got '1,2,3'"),
        (["--params", "m1=-1"], "--params: Params.m1 must be positive, got -1.0"),
        (["--params", "kk=1"], "--params: unknown parameter 'kk'; the fields are m1, m2, l1"),
        (["--params", "k=abc"], "--params: k must be a number, got 'abc'"),
        (["--params", "k=inf"], "--params: Params.k must be finite, got inf"),
        (["--format", "gif"], "argument --format: --format must be one or more of png, pdf, svg, got 'gif'"),
    ],
)
@pytest.mark.parametrize("script", [main_task1, main_task2])
def test_command_line_mistakes_print_one_line_and_exit_2(script, args, message, tmp_path, capsys):
    status, lines = cli_error(script.main, [*args, "--results", str(tmp_path), "--out", str(tmp_path)], capsys)
    assert status == 2
    assert len(lines) == 1 and message in lines[0], lines
    assert not any(tmp_path.iterdir())  # before any computing: nothing written


@pytest.mark.parametrize("script", ["main_task1.py", "main_task2.py"])
def test_command_line_mistake_from_the_shell_has_no_traceback(script, tmp_path):
    proc = subprocess.run([sys.executable, script, "--T", "0.001", "--results", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"{script}: error: --T: T must hold at least two samples of dt = 0.005 s, got T = 0.001"]


def test_help_describes_each_script_only():
    for script, own, other in (("main_task1.py", "--T-compare", "--window"), ("main_task2.py", "--window",
                                                                              "--T-compare")):
        text = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True).stdout
        assert text.splitlines()[2].startswith(f"Task {script[9]}") or f"Task {script[9]}:" in text
        assert own in text and other not in text and "../shared" not in text and "SPEC" not in text
