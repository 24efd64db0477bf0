"""Smoke tests of main_task3.py and main_task4.py: result files, statuses, exit codes, command lines."""

import shutil

import numpy as np
import pytest

import main_task3
import main_task4
from conftest import T_SHORT, cli_error, short_config
from flexlink.app import config, limits, pipeline, results_io
from flexlink.base.errors import NumericalError

N = round(T_SHORT / 0.005)


@pytest.fixture
def results(short_results, tmp_path):
    folder = tmp_path / "results"
    shutil.copytree(short_results, folder)
    return folder


def run(main, results, tmp_path, *extra):
    return main(["--T", str(T_SHORT), "--results", str(results), "--out", str(tmp_path / "img"), *extra])


def test_smoke_main_task3(results, tmp_path, capsys):
    assert run(main_task3.main, results, tmp_path, "--trials", "3", "--pulse", "--mass-mismatch", "0.05") == 0
    cfg = short_config(("tracking.trials", 3), ("tracking.pulse", True), ("tracking.mass_mismatch", 0.05))
    folder = cfg.folder(tmp_path / "img", "task3", "Task3")
    assert folder.name == "T-10_mass-mismatch-0.05_pulse_trials-3"
    for name in ("tracking_positions_torque", "tracking_velocities", "position_errors", "velocity_errors",
                 "torque_error", "robustness", "scenario_pulse"):
        assert (folder / f"{name}.png").stat().st_size > 10_000, name
    nominal = pipeline.ensure_nominal(cfg, results)
    data, reason = pipeline.read(cfg, "task3", results, nominal)
    assert reason is None
    np.testing.assert_array_equal(data["delta"], [0.441, 0.055, 0.413, 0.123])
    np.testing.assert_allclose(data["x"][0], data["x_opt"][0] + data["delta"])
    assert data["u"].shape == (N - 1,) and data["u_opt"].shape == (N - 1,)
    # the heavier plant runs every loop: proportional feedback keeps an offset (no integral action)
    assert str(data["status"]) == "not_settled" and float(data["final_error"]) > 0.01
    out = capsys.readouterr().out
    assert "TV-LQR: success" in out and "pulse, TV-LQR" in out and "plant masses x1.05" in out
    assert "recomputing" not in out  # the nominal came from task2.npz
    assert "wrote 8 files:" in out
    assert all(len(line) <= 100 for line in out.splitlines() if not line.startswith("  /")), \
        [line for line in out.splitlines() if len(line) > 100 and not line.startswith("  /")]


def test_smoke_main_task4(results, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(limits, "SLOW_RUN_S", 0.0)  # so that the warning of a long horizon shows here
    assert run(main_task4.main, results, tmp_path, "--trials", "2", "--perturbation", "0.1,0.2,0.1,0.2") == 0
    cfg = short_config(("tracking.trials", 2), ("tracking.perturbation", (0.1, 0.2, 0.1, 0.2)))
    folder = cfg.folder(tmp_path / "img", "task4", "Task4")
    for name in ("tracking_positions_torque", "tracking_velocities", "position_errors", "velocity_errors",
                 "torque_correction", "mpc_vs_tvlqr", "robustness"):
        assert (folder / f"{name}.png").stat().st_size > 10_000, name
    nominal = pipeline.ensure_nominal(cfg, results)
    data, reason = results_io.read(pipeline.result_path(cfg, "task4", results), "mpc", cfg.slice("task4"),
                                   nominal.fingerprint)
    assert reason is None
    assert data["qp_time_s"].shape == (N - 1,) and data["qp_status"].shape == (N - 1,)
    assert int(data["fallbacks"]) == np.count_nonzero(data["qp_status"]) == 0
    assert float(data["u_min"]) == -1.5 and float(data["u_max"]) == 15.0 and int(data["horizon"]) == 25
    assert str(data["terminal"]) == "cost-to-go"
    assert data["u"].min() >= -1.5 and data["u"].max() <= 15.0
    out = capsys.readouterr().out
    assert "MPC steps:" in out and "MPC (cost-to-go): success" in out and "TV-LQR, MPC weights: success" in out
    assert (f"warning: with H = 25 a step with a bound active takes about {limits.qp_step_seconds(25):.2g} s: Task 4 "
            "may take up to 0 s") in out
    assert all(len(line) <= 100 for line in out.splitlines() if not line.startswith("  /")), \
        [line for line in out.splitlines() if len(line) > 100 and not line.startswith("  /")]


def test_stale_nominal_is_recomputed_and_said(results, tmp_path, capsys):
    path = pipeline.result_path(short_config(), "task2", results)
    path.write_bytes(b"not a zip file")
    assert run(main_task3.main, results, tmp_path, "--no-plots") == 0
    out = capsys.readouterr().out
    assert f"recomputing Task 2's optimum: {path}: is not a readable result file" in out
    assert results_io.read(path, "trajectory", short_config().slice("task2")).reason is None
    # (from x_opt(0): the short Set 2 loop is judged by the nominal alone, never lost)
    assert run(main_task3.main, results, tmp_path, "--no-plots", "--set", "2", "--perturbation", "0,0,0,0") == 0
    out = capsys.readouterr().out  # another set has its own folder; a first run computes, it does not "recompute"
    assert "computing Task 2's optimum (" in out and "set-2/task2.npz does not exist yet)" in out
    assert "recomputing" not in out


def test_a_diverging_closed_loop_writes_its_result_and_exits_1(results, tmp_path, capsys):
    status, lines = cli_error(main_task3.main, ["--T", str(T_SHORT), "--results", str(results), "--no-plots",
                                                "--perturbation", "1e6,0,0,0"], capsys)
    assert status == 1
    assert len(lines) == 1 and "failed: diverged: Task 3's closed loop DIVERGED at t = " in lines[0]
    cfg = short_config(("tracking.perturbation", (1e6, 0.0, 0.0, 0.0)))
    with np.load(pipeline.result_path(cfg, "task3", results)) as data:
        assert str(data["status"]) == "diverged" and not np.isfinite(float(data["final_error"]))
    reason = results_io.read(pipeline.result_path(cfg, "task3", results), "tracking", cfg.slice("task3")).reason
    assert reason.endswith("holds a run with status diverged")  # never reused


def test_a_closed_loop_that_does_not_settle_says_so_and_exits_0(results, tmp_path, capsys):
    assert run(main_task4.main, results, tmp_path, "--no-plots", "--terminal", "Q") == 0
    out = capsys.readouterr().out
    assert "Task 4: not settled: largest error over the last 5 s" in out and "> 0.001" in out
    assert ", not settled" in out and "inf" not in out


def test_bounds_that_cannot_hold_the_nominal_give_one_warning(results, tmp_path, capsys):
    with pytest.raises(NumericalError, match="^lost: "):  # 5 N m cannot hold the arm at eq2: it never gets there
        run(main_task4.main, results, tmp_path, "--no-plots", "--u-max", "5")
    warnings = [line for line in capsys.readouterr().out.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "the nominal torque leaves [-1.5, 5] N m at step" in warnings[0]


@pytest.mark.parametrize(
    "script, args, message",
    [
        (main_task4, ["--u-min", "5", "--u-max", "1"], "--u-max: u_min must be below u_max, got 5 >= 1"),
        (main_task4, ["--horizon", "0"], "--horizon: mpc.horizon must be at least 1, got 0"),
        (main_task4, ["--horizon", "300000"], "largest horizon that fits is H = "),
        (main_task4, ["--terminal", "P"], "--terminal: mpc.terminal must be one of cost-to-go, Q, dare, got 'P'"),
        (main_task3, ["--perturbation", "1,2,3"], "--perturbation must be 4 finite numbers a,b,c,d, got '1,2,3'"),
        (main_task4, ["--perturbation", "1,2,3,nan"], "4 finite numbers a,b,c,d, got '1,2,3,nan'"),
        (main_task3, ["--trials", "-1"], "--trials: tracking.trials must be at least 0, got -1"),
        (main_task3, ["--seed", "x"], "--seed must be an integer, got 'x'"),
        (main_task3, ["--mass-mismatch", "-1"], "--mass-mismatch: tracking.mass_mismatch must be > -1, got -1.0"),
        (main_task3, ["--settle-tol", "0"], "--settle-tol: tracking.settle_tol must be > 0, got 0.0"),
        (main_task4, ["--Q", "1,1,1,-1"], "--Q: mpc.Q[3] must be >= 0, got -1.0"),
        (main_task4, ["--mpc", "quadratic"], "--mpc: mpc.kind must be one of ltv, nonlinear, got 'quadratic'"),
        (main_task4, ["--mpc", "nonlinear", "--sqp-iterations", "0"],
         "--sqp-iterations: mpc.sqp_iterations must be at least 1, got 0"),
        (main_task4, ["--sqp-iterations", "3"],
         "--sqp-iterations: sqp_iterations = 3 needs mpc.kind = nonlinear: the LTV MPC solves one QP a step"),
    ],
)
def test_command_line_mistakes_exit_2_with_one_line_before_any_computing(script, args, message, tmp_path, capsys,
                                                                        no_solver):
    status, lines = cli_error(script.main, [*args, "--results", str(tmp_path), "--out", str(tmp_path)], capsys)
    assert status == 2
    assert len(lines) == 1 and message in lines[0], lines
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("flag", ["--out", "--results"])
@pytest.mark.parametrize("fault", ["a file", "under a file"])
@pytest.mark.parametrize("script", [main_task3, main_task4])
def test_path_faults_exit_2_before_any_computing(script, flag, fault, tmp_path, capsys, no_solver):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file")
    path = blocker if fault == "a file" else blocker / "sub"
    other = "--results" if flag == "--out" else "--out"
    status, lines = cli_error(script.main, [flag, str(path), other, str(tmp_path / "ok")], capsys)
    assert status == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"{script.__name__}.py: error: {flag}: ") or f"error: {flag}: " in lines[0]
    assert str(path) in lines[0]


def test_a_failed_recomputation_of_the_nominal_exits_1(tmp_path, capsys):
    # Task 3 has no --max-iter; a TOML file sets Newton's limit for the nominal instead
    toml = tmp_path / "slow.toml"
    toml.write_text("[newton]\nmax_iter = 1\n[task2]\nT = 10.0\n")
    status, lines = cli_error(main_task3.main, ["--config", str(toml), "--results", str(tmp_path / "r"),
                                                "--no-plots"], capsys)
    assert status == 1
    assert len(lines) == 1 and "failed: max_iter: Task 2's optimum did not converge" in lines[0]


def test_robustness_commands_do_not_overwrite_each_other_or_the_defaults():
    a = config.build([("tracking.trials", 200, "t"), ("tracking.pulse", True, "t"),
                      ("tracking.mass_mismatch", 0.1, "t")])
    b = config.build([("tracking.trials", 200, "t"), ("tracking.pulse", True, "t"),
                      ("tracking.mass_mismatch", 0.1, "t"), ("mpc.terminal", "Q", "t")])
    folders = {c.folder("images", "task4", "Task4") for c in (config.DEFAULT, a, b)}
    results = {pipeline.result_path(c, "task4", "results") for c in (config.DEFAULT, a, b)}
    assert len(folders) == 3 and len(results) == 3
    assert pipeline.result_path(a, "task2", "results") == pipeline.result_path(config.DEFAULT, "task2", "results")


FOUR = "1.144,1.808,1.608,0.988"  # four times the report's Task 4 delta


@pytest.fixture
def full(full_results, tmp_path):
    folder = tmp_path / "full"
    shutil.copytree(full_results, folder)
    return folder


@pytest.mark.parametrize("script, args, initial", [(main_task3, ["--perturbation", "3,3,3,3"], "3"),
                                                  (main_task4, ["--perturbation", FOUR], "1.81")])
def test_a_lost_closed_loop_exits_1_with_one_line(script, args, initial, full, capsys):
    status, lines = cli_error(script.main, [*args, "--no-plots", "--results", str(full)], capsys)
    assert status == 1 and len(lines) == 1, lines
    assert lines[0].endswith(f"failed: lost: the error over the last 5 s ({lines[0].split('(')[1].split(')')[0]}) "
                             f"is not below half the initial error ({initial})")
    assert float(lines[0].split("(")[1].split(")")[0]) > 4.0


def test_the_nmpc_settles_from_four_times_the_reports_delta_and_records_its_phases(full, capsys):
    assert main_task4.main(["--perturbation", FOUR, "--mpc", "nonlinear", "--no-plots", "--results", str(full)]) == 0
    out = capsys.readouterr().out
    assert "Task 4, NMPC RTI, delta = [1.144, 1.808, 1.608, 0.988]: settled" in out
    assert "phases: preparation median" in out and "feedback median" in out
    cfg = config.build([("tracking.perturbation", (1.144, 1.808, 1.608, 0.988), "t"), ("mpc.kind", "nonlinear", "t")])
    path = pipeline.result_path(cfg, "task4", full)
    assert path.parent.name == "delta-1.144,1.808,1.608,0.988_mpc-nonlinear"
    nominal = pipeline.ensure_nominal(cfg, full)
    data, reason = results_io.read(path, "mpc", cfg.slice("task4"), nominal.fingerprint)
    assert reason is None
    assert str(data["mpc_kind"]) == "nonlinear" and str(data["mpc_name"]) == "NMPC RTI"
    assert int(data["sqp_iterations"]) == 1 and np.all(data["qp_iterations"] == 1)
    steps = data["u"].shape[0]
    assert data["prep_time_s"].shape == data["feedback_time_s"].shape == (steps,) and data["prep_time_s"].min() > 0
    assert float(data["last_window_error"]) < 1e-5 and data["u"].max() <= 15.0 and data["u"].min() >= -1.5
