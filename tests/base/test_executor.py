"""The pools of base.executor: closures without pickling, results in the order of the items whatever order
they finish in, each item heard of as it finishes, failures as one line and never a hang, a killed child's item
run again, quiet children on Ctrl-C; the same contract on dask (tests/app/test_basin.py runs the maps)."""

import concurrent.futures
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from flexlink.base import executor
from flexlink.base.errors import InputError, NumericalError, OutputError

needs_fork = pytest.mark.skipif(not executor.CAN_FORK, reason="this system cannot fork")
ROOT = pathlib.Path(__file__).resolve().parents[2]


@needs_fork
def test_a_closure_runs_in_a_child_and_only_its_result_comes_back():
    big = np.arange(10**6)  # shared by fork, never pickled
    pool = executor.ForkPool(2)
    jobs = [pool.submit(lambda k: (os.getpid(), float(big[k])), k) for k in (3, 5, 7)]
    results = [job.result() for job in jobs]
    assert [v for _, v in results] == [3.0, 5.0, 7.0]
    assert all(pid != os.getpid() for pid, _ in results)


@needs_fork
def test_at_most_workers_children_run_at_once():
    pool = executor.ForkPool(1)
    first = pool.submit(os.getpid)
    second = pool.submit(os.getpid)  # waits for the first child before forking
    assert first.done() and not second.done()
    assert first.result() != second.result()


def test_no_pool_claims_the_executor_interface_it_does_not_keep():
    """Issue 23: the pools' jobs complete in ``result()``, so they are not ``concurrent.futures`` objects."""
    for pool in (executor.ForkPool(1), executor.SerialPool()):
        assert not isinstance(pool, concurrent.futures.Executor)
        assert not isinstance(pool.submit(abs, -1), concurrent.futures.Future)


@needs_fork
def test_a_jobs_result_honours_its_timeout_and_the_job_goes_on():
    job = executor.ForkPool(1).submit(_nap, 7, 0.5)
    with pytest.raises(TimeoutError, match="did not finish within 0.05 s"):
        job.result(timeout=0.05)
    assert not job.done() and job.result(timeout=30)[0] == 7 and job.done()


@needs_fork
@pytest.mark.parametrize("error", [InputError("bad value", field="mpc.horizon"), NumericalError("diverged", "x"),
                                   OutputError("/a/b.png", "no space left on the device")])
def test_the_projects_errors_come_back_whole(error):
    def fail():
        raise error

    with pytest.raises(type(error)) as raised:
        executor.ForkPool(1).submit(fail).result()
    assert str(raised.value) == str(error) and getattr(raised.value, "field", None) == getattr(error, "field", None)


@needs_fork
def test_a_bug_in_a_child_is_one_line_and_a_killed_child_does_not_hang(capfd):
    pool = executor.ForkPool(3)
    bug = pool.submit(lambda: 1 / 0)
    killed = pool.submit(lambda: os.kill(os.getpid(), signal.SIGKILL))
    exited = pool.submit(lambda: os._exit(3))
    with pytest.raises(executor.WorkerError, match=r"^a worker process failed: ZeroDivisionError: division by zero$"):
        bug.result()
    with pytest.raises(executor.WorkerError, match=f"exited with status {-signal.SIGKILL}$"):
        killed.result()
    with pytest.raises(executor.WorkerError, match="exited with status 3$"):
        exited.result()
    assert "ZeroDivisionError" in capfd.readouterr().err  # the bug's traceback went to stderr


def _nap(k, seconds):
    time.sleep(seconds)
    return k, os.getpid()


@needs_fork
def test_map_returns_the_items_order_and_hears_of_each_as_it_finishes_without_a_thread():
    threads = threading.active_count()
    heard = []

    def on_result(k, value):
        heard.append(k)
        assert threading.active_count() == threads  # everything in the caller's thread

    # item 0 sleeps longest: it finishes last, but its result comes first
    results = executor.ForkPool(3).map(_nap, [(0, 0.6), (1, 0.0), (2, 0.2)], on_result)
    assert [k for k, _ in results] == [0, 1, 2]
    assert heard == [1, 2, 0]  # as they finished, not in the items' order
    assert len({pid for _, pid in results} | {os.getpid()}) == 4


@needs_fork
def test_map_runs_again_the_item_of_a_killed_child_and_gives_up_on_one_that_always_dies(tmp_path):
    def once(k):
        mark = tmp_path / f"ran-{k}"
        if k == 1 and not mark.exists():  # the first run of item 1 dies as a lost worker would
            mark.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return k * k

    assert executor.ForkPool(2).map(once, [(k,) for k in range(4)]) == [0, 1, 4, 9]
    with pytest.raises(executor.WorkerError, match=f"exited with status {-signal.SIGKILL}$"):
        executor.ForkPool(2).map(lambda: os.kill(os.getpid(), signal.SIGKILL), [()])


@needs_fork
def test_a_failed_item_raises_here_and_ends_the_others(tmp_path):
    def item(k):
        if k == 0:
            raise InputError("a bad item")
        time.sleep(30)  # ended by the failure of item 0, long before this
        (tmp_path / "finished").touch()

    t0 = time.monotonic()
    with pytest.raises(InputError, match="a bad item"):
        executor.ForkPool(2).map(item, [(0,), (1,)])
    assert not (tmp_path / "finished").exists() and time.monotonic() - t0 < 30


@needs_fork
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_child_exits_quietly_on_sigint_and_sigterm(capfd, sig):
    job = executor.ForkPool(1).submit(lambda: (os.kill(os.getpid(), sig), time.sleep(5)))
    with pytest.raises(executor.WorkerError, match=f"exited with status {executor.INTERRUPTED}$"):
        job.result()
    assert "Traceback" not in capfd.readouterr().err


def test_serial_pool_and_split_map_give_the_same_results():
    items = np.arange(11)
    parts = executor.split_map(lambda part: [int(v) ** 2 for v in part], items, 3)
    assert [v for p in parts for v in p] == [int(v) ** 2 for v in items] and len(parts) == 3
    job = executor.SerialPool().submit(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        job.result()
    heard = []
    assert executor.SerialPool().map(_nap, [(0, 0.0), (1, 0.0)], lambda k, v: heard.append(k))[1][0] == 1
    assert heard == [0, 1] and executor.pool(1).__class__ is executor.SerialPool


@needs_fork
def test_split_map_on_two_jobs_runs_the_second_part_in_a_worker():
    parts = executor.split_map(lambda part: (os.getpid(), list(part)), list(range(7)), 2)
    assert [items for _, items in parts] == [[0, 1, 2, 3], [4, 5, 6]]  # contiguous, in order
    assert parts[0][0] == os.getpid() != parts[1][0]


@needs_fork
def test_a_part_that_raises_raises_in_the_caller():
    def part(items):
        if 5 in items:
            raise InputError("a bad part")
        return items

    with pytest.raises(InputError, match="a bad part"):
        executor.split_map(part, list(range(6)), 2)


def test_one_job_runs_everything_here():
    assert executor.split_map(lambda part: (os.getpid(), len(part)), list(range(5)), 1) == [(os.getpid(), 5)]


def test_the_fork_path_imports_nothing_of_dask():
    code = ("import sys, main_studies, run_all\n"
            "from flexlink.base import executor\n"
            "assert executor.open_pool('fork', 2).map(abs, [(-1,), (-2,)]) == [1, 2]\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_executor_and_the_scheduler_are_checked():
    with pytest.raises(InputError, match="--executor must be one of fork, dask, got 'ray'"):
        executor.open_pool("ray")
    with pytest.raises(InputError, match="--scheduler needs --executor dask"):
        executor.open_pool("fork", scheduler="tcp://127.0.0.1:1")
