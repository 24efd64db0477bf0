"""Smoke tests of main_task3.py and main_task4.py, their result files and command lines."""

import shutil

import numpy as np
import pytest

import main_task3
import main_task4
import results_io
from conftest import T_SHORT, cli_error

N = round(T_SHORT / 0.005)


@pytest.fixture
def results(short_results, tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    shutil.copy(short_results / "task2.npz", folder / "task2.npz")
    return folder


def run(main, results, tmp_path, *extra):
    return main(["--T", str(T_SHORT), "--results", str(results), "--out", str(tmp_path / "img"), *extra])


def test_smoke_main_task3(results, tmp_path, capsys):
    assert run(main_task3.main, results, tmp_path, "--trials", "3", "--pulse", "--mass-mismatch") == 0
    for name in ("tracking_positions_torque", "tracking_velocities", "position_errors", "velocity_errors",
                 "torque_error", "robustness"):
        assert (tmp_path / "img" / "Task3" / f"{name}.png").stat().st_size > 10_000, name
    data, reason = results_io.load(results / "task3.npz", results_io.TRACKING_KEYS, 1, 0.005, N)
    assert reason is None
    np.testing.assert_array_equal(data["delta"], [0.441, 0.055, 0.413, 0.123])
    np.testing.assert_allclose(data["x"][0], data["x_opt"][0] + data["delta"])
    assert data["u"].shape == (N - 1,) and data["u_opt"].shape == (N - 1,)
    out = capsys.readouterr().out
    assert "TV-LQR: success" in out and "torque pulse" in out and "masses and inertias x1.1" in out
    assert "recomputing" not in out  # the nominal came from task2.npz


def test_smoke_main_task4(results, tmp_path, capsys):
    assert run(main_task4.main, results, tmp_path, "--trials", "2", "--perturbation", "0.1,0.2,0.1,0.2") == 0
    for name in ("tracking_positions_torque", "tracking_velocities", "position_errors", "velocity_errors",
                 "torque_correction", "mpc_vs_tvlqr", "robustness"):
        assert (tmp_path / "img" / "Task4" / f"{name}.png").stat().st_size > 10_000, name
    data, reason = results_io.load(results / "task4.npz", results_io.MPC_KEYS, 1, 0.005, N)
    assert reason is None
    assert data["qp_time_s"].shape == (N - 1,) and data["qp_status"].shape == (N - 1,)
    assert int(data["fallbacks"]) == np.count_nonzero(data["qp_status"]) == 0
    assert float(data["u_min"]) == -1.5 and float(data["u_max"]) == 15.0 and int(data["horizon"]) == 25
    assert data["u"].min() >= -1.5 and data["u"].max() <= 15.0
    out = capsys.readouterr().out
    assert "MPC step time: median" in out and "MPC (terminal Q): success" in out and "TV-LQR: success" in out


def test_stale_nominal_is_recomputed_and_said(results, tmp_path, capsys):
    (results / "task2.npz").write_bytes(b"not a zip file")
    assert run(main_task3.main, results, tmp_path, "--no-plots") == 0
    out = capsys.readouterr().out
    assert "recomputing Task 2's optimal trajectory" in out and "is corrupt" in out
    assert results_io.load(results / "task2.npz", results_io.TRAJECTORY_KEYS, 1, 0.005, N)[1] is None
    assert run(main_task3.main, results, tmp_path, "--no-plots", "--set", "2") == 0
    assert "was made with parameter set 1, not 2" in capsys.readouterr().out


@pytest.mark.parametrize(
    "script, args, message",
    [
        (main_task4, ["--u-min", "5", "--u-max", "1"], "--u-min must be below --u-max, got 5 >= 1"),
        (main_task4, ["--horizon", "0"], "argument --horizon: --horizon must be at least 1, got '0'"),
        (main_task4, ["--terminal", "P"], "argument --terminal: invalid choice: 'P'"),
        (main_task3, ["--perturbation", "1,2,3"], "--perturbation must be four finite numbers a,b,c,d, got '1,2,3'"),
        (main_task4, ["--perturbation", "1,2,3,nan"], "four finite numbers a,b,c,d, got '1,2,3,nan'"),
        (main_task3, ["--trials", "-1"], "--trials must be at least 0"),
        (main_task3, ["--seed", "x"], "--seed must be an integer, got 'x'"),
    ],
)
def test_command_line_mistakes_exit_2_with_one_line(script, args, message, tmp_path, capsys):
    status, lines = cli_error(script.main, [*args, "--results", str(tmp_path)], capsys)
    assert status == 2
    assert len(lines) == 1 and message in lines[0], lines
