"""Smoke tests of main_task1.py and main_task2.py, and their command lines."""

import subprocess
import sys

import numpy as np
import pytest

import main_task1
import main_task2
import results_io
from conftest import cli_error

FIGURES = ["optimal_positions_torque", "optimal_velocities", "evolution_positions_torque", "evolution_velocities",
           "cost", "descent_norm"]


def test_smoke_main_task1_writes_figures_and_results(tmp_path):
    args = ["--T", "3", "--T-compare", "2", "--out", str(tmp_path / "img"), "--results", str(tmp_path / "res")]
    assert main_task1.main(args) == 0
    for folder, armijo in (("Task1", (0, 1, 5)), ("Task1_10s", (0, 1, 5))):
        for name in FIGURES + [f"armijo_iter{k}" for k in armijo]:
            assert (tmp_path / "img" / folder / f"{name}.png").stat().st_size > 10_000, (folder, name)
    data, reason = results_io.load(tmp_path / "res" / "task1.npz", results_io.TRAJECTORY_KEYS, 1, 0.005, 600)
    assert reason is None
    assert data["x"].shape == (600, 4) and data["u"].shape == (599,) and data["t"][-1] == pytest.approx(2.995)
    assert bool(data["converged"]) and data["descent_norm_history"][-1] <= 1e-6
    np.testing.assert_allclose(data["params"], [1, 1, 1, 1, 0.5, 0.5, 0.33, 0.33, 1, 1, 0.5, 9.81])
    data10, reason = results_io.load(tmp_path / "res" / "task1_T10.npz", results_io.TRAJECTORY_KEYS, 1, 0.005, 400)
    assert reason is None and data10["R"][0, 0] == 0.1 and data10["Q"][2, 2] == 0.1


def test_smoke_main_task2_without_plots(tmp_path, capsys):
    args = ["--T", "30.5", "--no-plots", "--hessian", "exact", "--out", str(tmp_path / "img"),
            "--results", str(tmp_path / "res")]
    assert main_task2.main(args) == 0
    assert not (tmp_path / "img").exists()
    data, reason = results_io.load(tmp_path / "res" / "task2.npz", results_io.TRAJECTORY_KEYS, 1, 0.005, 6100)
    assert reason is None and str(data["hessian"]) == "exact"
    out = capsys.readouterr().out
    assert "iter  1  J = " in out and "Task 2, T = 30.5 s: converged" in out


def test_a_run_that_does_not_converge_exits_1(tmp_path, capsys):
    args = ["--T", "30.5", "--max-iter", "2", "--no-plots", "--results", str(tmp_path)]
    assert main_task2.main(args) == 1
    assert "max_iter after 2 iterations" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--set", "4"], "argument --set: invalid choice: 4"),
        (["--dt", "-0.01"], "argument --dt: --dt must be positive, got '-0.01'"),
        (["--T", "nan"], "argument --T: --T must be finite, got 'nan'"),
        (["--max-iter", "x"], "argument --max-iter: --max-iter must be an integer, got 'x'"),
        (["--tol", "0"], "argument --tol: --tol must be positive, got '0'"),
        (["--hessian", "bfgs"], "argument --hessian: invalid choice: 'bfgs'"),
        (["--T", "0.001", "--no-plots"], "error: T must hold at least two samples of dt = 0.005, got T = 0.001"),
    ],
)
@pytest.mark.parametrize("script", [main_task1, main_task2])
def test_command_line_mistakes_print_one_line_and_exit_2(script, args, message, tmp_path, capsys):
    status, lines = cli_error(script.main, [*args, "--results", str(tmp_path)], capsys)
    assert status == 2
    assert len(lines) == 1 and message in lines[0], lines


@pytest.mark.parametrize("script", ["main_task1.py", "main_task2.py"])
def test_command_line_mistake_from_the_shell_has_no_traceback(script, tmp_path):
    proc = subprocess.run([sys.executable, script, "--T", "0.001", "--results", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"{script}: error: T must hold at least two samples of dt = 0.005, got T = 0.001"]
