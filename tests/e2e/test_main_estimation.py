"""The real conditions through the scripts: seeded noise, the result files' configuration, bad options."""

import shutil

import numpy as np
import pytest

import main_task3
import main_task4
from conftest import T_SHORT, cli_error, short_config
from flexlink.app import pipeline, runs


def test_noise_is_seeded_so_two_runs_give_identical_result_files(short_results, tmp_path):
    args = ["--T", str(T_SHORT), "--no-plots", "--measure", "positions", "--noise", "1e-3", "--torque-noise",
            "0.05", "--seed", "4"]
    arrays = []
    for run in range(2):
        folder = tmp_path / f"r{run}"


        shutil.copytree(short_results, folder)
        assert main_task3.main(args + ["--results", str(folder)]) == 0
        cfg = short_config(("tracking.measure", "positions"), ("tracking.noise", (1e-3,)),
                           ("tracking.torque_noise", 0.05), ("tracking.seed", 4))
        with np.load(pipeline.result_path(cfg, "task3", folder)) as data:
            arrays.append({k: data[k] for k in data.files if k != "wall_time_s"})
    assert arrays[0].keys() == arrays[1].keys() and "e_hat" in arrays[0]
    for key in arrays[0]:
        np.testing.assert_array_equal(arrays[0][key], arrays[1][key], err_msg=key)
    other = short_config(("tracking.measure", "positions"), ("tracking.noise", (1e-3,)), ("tracking.seed", 5))
    assert other.tag("task3") != cfg.tag("task3")


def test_noise_and_mismatch_are_in_the_result_files_configuration(short_results, tmp_path):
    import shutil

    shutil.copytree(short_results, tmp_path / "r")
    args = ["--T", str(T_SHORT), "--no-plots", "--stiffness-mismatch", "0.2", "--friction-mismatch", "-0.3",
            "--results", str(tmp_path / "r")]
    assert main_task4.main(args) == 0
    cfg = short_config(("tracking.stiffness_mismatch", 0.2), ("tracking.friction_mismatch", -0.3))
    loaded = pipeline.read(cfg, "task4", tmp_path / "r", pipeline.ensure_nominal(cfg, tmp_path / "r"))
    assert loaded.reason is None
    plant = runs.plant_of(cfg, cfg.params)
    assert plant.k == pytest.approx(0.6) and plant.f1 == pytest.approx(0.7) and plant.m1 == 1.0


@pytest.mark.parametrize(
    "args, message",
    [
        (["--noise=-1e-3"], "--noise: tracking.noise[0] must be >= 0, got -0.001"),
        (["--noise", "1,2,3"], "--noise: tracking.noise must be 1 or 4 numbers for measure = full"),
        (["--measure", "velocity"], "--measure: tracking.measure must be one of full, positions, got 'velocity'"),
        (["--mass-mismatch", "-1"], "--mass-mismatch: tracking.mass_mismatch must be > -1, got -1.0"),
        (["--stiffness-mismatch", "-2"], "--stiffness-mismatch: tracking.stiffness_mismatch must be > -1"),
        (["--torque-noise=-0.1"], "--torque-noise: tracking.torque_noise must be >= 0, got -0.1"),
        (["--estimator", "maybe"], "--estimator: tracking.estimator must be one of auto, on, off"),
        (["--measure", "positions", "--estimator", "off"], "estimator = off needs measure = full"),
        (["--kf-process", "0"], "--kf-process: tracking.kf_process must be > 0, got 0.0"),
    ],
)
def test_bad_estimation_options_exit_2_with_one_line(args, message, tmp_path, capsys):
    status, lines = cli_error(main_task4.main, [*args, "--results", str(tmp_path)], capsys)
    assert status == 2 and len(lines) == 1 and message in lines[0], lines
