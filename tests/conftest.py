"""Shared fixtures and helpers: short configurations and nominals, command-line runs."""

import pytest

from flexlink import cli
from flexlink.app import config, pipeline

T_SHORT = 10.0  # 2000 samples; the transition keeps the report's fractions of the horizon


def short_config(*settings, T=T_SHORT):
    """The default configuration with Task 2 on ``T`` seconds and ``settings`` ``(path, value)`` applied."""
    return config.build([("task2.T", T, "test")] + [(path, value, "test") for path, value in settings])


@pytest.fixture(scope="session")
def short_results(tmp_path_factory):
    """A results root holding Task 2's optimum for T_SHORT (Set 1)."""
    folder = tmp_path_factory.mktemp("results")
    pipeline.ensure_nominal(short_config(), folder, log=lambda line: None)
    return folder


@pytest.fixture(scope="session")
def short_nominal(short_results):
    lines = []
    nominal = pipeline.ensure_nominal(short_config(), short_results, log=lines.append)
    assert lines == []  # read back, not recomputed
    return nominal


def cli_error(main, args, capsys):
    """Run ``main(args)`` as the command line does; returns ``(status, stderr lines)``."""
    try:
        status = cli.run(main, args)
    except SystemExit as stop:
        status = stop.code
    return status, capsys.readouterr().err.strip().splitlines()


@pytest.fixture(scope="session")
def full_results(tmp_path_factory):
    """A results root holding Task 2's optimum on the default horizon (Set 1, T = 30.5 s)."""
    folder = tmp_path_factory.mktemp("full")
    pipeline.ensure_nominal(config.DEFAULT, folder, log=lambda line: None)
    return folder


@pytest.fixture(scope="session")
def full_nominal(full_results):
    return pipeline.ensure_nominal(config.DEFAULT, full_results, log=lambda line: None)
