"""Forked workers: a split map runs its parts at once, in order, and a part's error reaches the caller."""

import os

import pytest

from flexlink.base import executor
from flexlink.base.errors import InputError

needs_fork = pytest.mark.skipif(not executor.CAN_FORK, reason="no os.fork")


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
