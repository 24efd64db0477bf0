"""The basin maps through main_studies.py: drawn, saved and reused with progress lines; an unreachable
scheduler; Ctrl-C."""

import pathlib
import re
import subprocess
import sys

import pytest

import main_studies
from conftest import ctrl_c, short_config
from flexlink import cli
from flexlink.app import regions

ROOT = pathlib.Path(__file__).resolve().parents[2]
T_TINY = 4.0  # shorter than the settle window: every loop is settled or not settled, and cheap


@pytest.mark.slow  # about 6 s: the connection is tried for CONNECT_S seconds
def test_an_unreachable_scheduler_is_one_line_and_exit_1_before_any_work(tmp_path):
    import socket

    with socket.socket() as s:  # a port on loopback that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = subprocess.run([sys.executable, "main_studies.py", "--only", "basin", "--executor", "dask", "--scheduler",
                          f"tcp://127.0.0.1:{port}", "--results", str(tmp_path), "--no-plots"], cwd=ROOT,
                         capture_output=True, text=True, timeout=10)
    assert out.returncode == 1
    assert out.stderr.splitlines() == [f"main_studies.py: failed: cannot reach the dask scheduler at "
                                       f"tcp://127.0.0.1:{port} " + out.stderr.split(f"{port} ", 1)[1].strip()]
    assert "Traceback" not in out.stderr and "computing" not in out.stdout and not any(tmp_path.iterdir())


def test_ctrl_c_on_a_running_study_exits_130_with_no_traceback(tmp_path):
    """Issue 28: SIGINT to the whole process group while forked children compute."""
    status, text, started = ctrl_c(["main_studies.py", "--only", "basin", "--grid", "4", "--T", "6", "--results",
                                    str(tmp_path), "--no-plots", "--jobs", "2"],
                                   r"^basin: \d+/48")  # the first chunks are back, the others computing
    assert started, text
    assert status == 130 and "Traceback" not in text, text
    assert text.rstrip().endswith("main_studies.py: interrupted")
    assert not list(tmp_path.rglob("*.tmp*")) and not list(tmp_path.rglob("basin*.npz"))


def test_main_studies_draws_saves_and_reuses_the_basin_with_progress_lines(tmp_path, capsys):
    args = ["--only", "basin", "--grid", "2", "--T", str(T_TINY), "--out", str(tmp_path / "img"), "--results",
            str(tmp_path / "res"), "--jobs", "2"]
    assert main_studies.main(args) == 0
    first = capsys.readouterr()
    cfg = short_config(T=T_TINY)
    name = regions.basin_name(2, regions.BASIN_PLANE)
    assert name == "basin_N-2" and (cfg.folder(tmp_path / "img", "all", "Studies") / f"{name}.png").is_file()
    lines = [line for line in first.err.splitlines() if line.startswith("basin: ")]
    assert lines and all(re.match(r"basin: \d+/12 \(\d+ %\) after [\d.]+ s, [\d.]+ cells/s, \d+ (min \d+ )?s left$",
                                  line) for line in lines), first.err
    assert lines[-1].startswith("basin: 12/12 (100 %)")
    assert main_studies.main(args) == 0  # the second run reads the file back
    second = capsys.readouterr()
    assert "basin: reused" in second.err and not any(line.startswith("basin: 12/12") for line in
                                                       second.err.splitlines())
    table = lambda out: out[out.index("Basin of attraction"):].split("\n\nstudies:")[0]  # noqa: E731
    assert table(first.out).splitlines()[1:] == table(second.out).splitlines()[1:]

    assert cli.run(main_studies.main, args[:2] + ["--grid", "1"] + args[4:]) == 2  # refused, naming the flag
    assert "--grid must be between 2 and 1001, got 1" in capsys.readouterr().err
