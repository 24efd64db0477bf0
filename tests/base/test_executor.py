"""The fork executor: closures without pickling, results in order, failures as one line and never a hang;
a split map runs its parts at once, in order, and a part's error reaches the caller."""

import os
import signal

import numpy as np
import pytest

from flexlink.base import executor
from flexlink.base.errors import InputError, NumericalError, OutputError

needs_fork = pytest.mark.skipif(not executor.CAN_FORK, reason="this system cannot fork")


@needs_fork
def test_a_closure_runs_in_a_child_and_only_its_result_comes_back():
    big = np.arange(10**6)  # shared by fork, never pickled
    pool = executor.ForkExecutor(2)
    futures = [pool.submit(lambda k: (os.getpid(), float(big[k])), k) for k in (3, 5, 7)]
    results = [f.result() for f in futures]
    assert [v for _, v in results] == [3.0, 5.0, 7.0]
    assert all(pid != os.getpid() for pid, _ in results)


@needs_fork
def test_at_most_max_workers_children_run_at_once():
    pool = executor.ForkExecutor(1)
    first = pool.submit(os.getpid)
    second = pool.submit(os.getpid)  # waits for the first child before forking
    assert first.done() and not second.done()
    assert first.result() != second.result()


@needs_fork
@pytest.mark.parametrize("error", [InputError("bad value", field="mpc.horizon"), NumericalError("diverged", "x"),
                                   OutputError("/a/b.png", "no space left on the device")])
def test_the_projects_errors_come_back_whole(error):
    def fail():
        raise error

    with pytest.raises(type(error)) as raised:
        executor.ForkExecutor(1).submit(fail).result()
    assert str(raised.value) == str(error) and getattr(raised.value, "field", None) == getattr(error, "field", None)


@needs_fork
def test_a_bug_in_a_child_is_one_line_and_a_killed_child_does_not_hang(capfd):
    pool = executor.ForkExecutor(2)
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


def test_serial_executor_and_split_map_give_the_same_results():
    items = np.arange(11)
    parts = executor.split_map(lambda part: [int(v) ** 2 for v in part], items, 3)
    assert [v for p in parts for v in p] == [int(v) ** 2 for v in items] and len(parts) == 3
    future = executor.SerialExecutor().submit(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        future.result()
    assert executor.executor(1).__class__ is executor.SerialExecutor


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
