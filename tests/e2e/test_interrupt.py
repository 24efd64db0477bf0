"""A long MPC run stops within a second of SIGTERM or Ctrl-C (SIGINT), wherever it computes: exit 130, one line,
no temporary file left (tests with a bounded wait, not timing benchmarks)."""

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
STOP_S = 1.0  # the bound on the time from the signal to the exit


def start(tmp_path, cache=None):
    """``main_task4.py --T 5 --horizon 2000`` in the background, once Task 2's optimum is written (the MPC's
    set-up and loop follow); ``cache``: a compile cache folder of its own (then the kernels compile)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if cache is not None:
        env["FLEXLINK_CACHE"] = str(cache)
    proc = subprocess.Popen([sys.executable, "main_task4.py", "--T", "5", "--horizon", "2000", "--results",
                             str(tmp_path / "results"), "--out", str(tmp_path / "images")], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    nominal = tmp_path / "results" / "T-5" / "task2.npz"
    deadline = time.monotonic() + 120
    while not nominal.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()
    return proc


def stopped(proc, sig, after):
    """Send ``sig`` ``after`` seconds into the MPC; the seconds until the process ended, its exit and stderr."""
    time.sleep(after)
    assert proc.poll() is None, "the run ended before the signal: the test needs a longer run"
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return time.monotonic() - t0, proc.returncode, err


def temporaries(folder):
    return [p for p in folder.rglob("*") if p.name.endswith(".tmp") or p.name.startswith(".tmp-")]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_mpc_loop_within_a_second(tmp_path, sig):
    proc = start(tmp_path)
    seconds, code, err = stopped(proc, sig, 0.5)
    assert code == 130 and err.strip().endswith("main_task4.py: interrupted"), err
    assert seconds <= STOP_S, f"stopped {seconds:.2f} s after the signal"
    assert temporaries(tmp_path) == [] and not (tmp_path / "results" / "T-5_horizon-2000" / "task4.npz").exists()


@pytest.mark.slow
def test_a_signal_stops_the_first_compile_within_a_second(tmp_path):
    """With an empty compile cache the signal comes while the kernels compile (the C compiler runs)."""
    proc = start(tmp_path, cache=tmp_path / "cache")
    seconds, code, err = stopped(proc, signal.SIGTERM, 1.0)
    assert code == 130 and seconds <= STOP_S, (seconds, code, err)
    assert temporaries(tmp_path) == []
