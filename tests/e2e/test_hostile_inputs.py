"""Extreme but typable values, and hostile environments: one line and an exit status, never a traceback."""

import os
import subprocess
import sys

import pytest

import main_studies
import main_task2
import main_task3
import main_task4
import run_all
from conftest import HERE, cli_error

T = "2"  # 400 samples


def outputs(tmp_path):
    return ["--results", str(tmp_path / "r"), "--out", str(tmp_path / "o"), "--no-plots"]


@pytest.mark.parametrize("main, args, status, message", [
    (main_task4.main, ["--Q", "1e20,1e20,1e20,1e20"], 2,
     "--Q: mpc.Q[0] must be <= 1e+12 (a larger weight makes the Riccati equations singular"),
    (main_task4.main, ["--R", "1e-100"], 1, "failed: singular: dare: the Riccati equation of these weights"),
    (main_task3.main, ["--estimator", "on", "--kf-process", "1e160"], 2,
     "--kf-process: tracking.kf_process must be <= 1e+06 (a larger sigma overflows its variance), got 1e+160"),
    (main_task3.main, ["--offset-free", "--kf-disturbance", "1e300"], 2, "--kf-disturbance: tracking.kf_disturbance"),
    (main_task3.main, ["--estimator", "on", "--kf-noise", "1e300"], 2, "--kf-noise: tracking.kf_noise[0] must be"),
    (main_task2.main, ["--R", "1e308"], 2, "--R: task2.R must be <= 1e+12"),
    (main_task2.main, ["--window", "-1,1.5"], 2, "--window: task2.window[0] must be >= 0, got -1.0"),
    (main_studies.main, ["--only", "horizon,horizon"], 2, "--only names horizon more than once"),
    (main_studies.main, ["--quick", "--full", "--only", "horizon"], 2, "--quick and --full exclude each other"),
])
def test_an_extreme_value_gives_one_line_and_its_status(main, args, status, message, tmp_path, capsys):
    got, lines = cli_error(main, ["--T", T, *args, *outputs(tmp_path)], capsys)
    assert got == status and len(lines) == 1 and message in lines[0], lines


def test_a_negative_first_number_of_a_list_is_a_value_not_a_flag(tmp_path, capsys):
    assert main_task3.main(["--T", T, "--perturbation", "-0.1,0.2,0,0", *outputs(tmp_path)]) == 0
    assert "delta--0.1,0.2,0,0" in capsys.readouterr().out  # the result's folder names the perturbation


def test_a_size_check_names_the_file_and_key_its_value_came_from(tmp_path, capsys):
    toml = tmp_path / "h.toml"
    toml.write_text("[mpc]\nhorizon = 100000\n")
    for main in (main_task4.main, run_all.main):
        status, lines = cli_error(main, ["--config", str(toml), "--results", str(tmp_path / "r"), "--out",
                                         str(tmp_path / "o")], capsys)
        assert status == 2 and len(lines) == 1 and f"{toml}: [mpc] horizon: the MPC's" in lines[0], lines
    toml.write_text("[mpc]\nu_min = 20\n")
    status, lines = cli_error(main_task4.main, ["--config", str(toml), *outputs(tmp_path)], capsys)
    assert status == 2 and f"{toml}: [mpc] u_min: u_min must be below u_max" in lines[0], lines


ROOT = HERE.parent


def script(args, env=None, stdout=subprocess.PIPE):
    return subprocess.run([sys.executable, str(ROOT / "main_task2.py"), "--T", T, *args], cwd=ROOT, env=env,
                          stdout=stdout, stderr=subprocess.PIPE, text=True, timeout=120)


def test_a_bad_mplbackend_is_ignored_for_files_and_refused_for_windows(tmp_path):
    env = dict(os.environ, MPLBACKEND="nonsense")
    files = script(["--results", str(tmp_path / "r"), "--out", str(tmp_path / "o")], env)
    assert files.returncode == 0 and (tmp_path / "o").exists(), files.stderr
    shown = script(["--results", str(tmp_path / "r"), "--out", str(tmp_path / "o"), "--show"], env)
    lines = shown.stderr.strip().splitlines()
    assert shown.returncode == 2 and len(lines) == 1 and "error: MPLBACKEND='nonsense'" in lines[0], shown.stderr


def test_a_standard_output_that_cannot_be_written_is_one_line_and_exit_1(tmp_path):
    with open("/dev/full", "w") as full:
        run = script(outputs(tmp_path), stdout=full)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 1 and len(lines) == 1, run.stderr
    assert lines[0].endswith("failed: cannot write the standard output: no space left on the device"), lines
