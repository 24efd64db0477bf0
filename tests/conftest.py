"""Shared fixtures and helpers: a short nominal trajectory, command-line runs."""

import pytest

import cli

import optimal_trajectory
import tracking

T_SHORT = 10.0  # 2000 samples; the transition keeps the report's fractions of the horizon


@pytest.fixture(scope="session")
def short_results(tmp_path_factory):
    """A results folder holding Task 2's optimum for T_SHORT (Set 1)."""
    folder = tmp_path_factory.mktemp("results")
    optimal_trajectory.nominal(folder, 1, 0.005, T_SHORT, log=lambda line: None)
    return folder


@pytest.fixture(scope="session")
def short_nominal(short_results):
    data, recomputed = optimal_trajectory.nominal(short_results, 1, 0.005, T_SHORT)
    assert not recomputed
    return tracking.Nominal.from_results(data)


def cli_error(main, args, capsys):
    """Run ``main(args)`` as the command line does; returns ``(status, stderr lines)``."""
    try:
        status = cli.run(main, args)
    except SystemExit as stop:
        status = stop.code
    return status, capsys.readouterr().err.strip().splitlines()
