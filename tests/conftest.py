"""Shared fixtures and helpers: short configurations and nominals, command-line runs; the kernels' two
modes and the markers of the layers.

Every test under ``tests/core`` and ``tests/solvers`` (the model, LQR, MPC, Newton, estimator) runs twice:
with compiled kernels and in CasADi's virtual machine (``FLEXLINK_JIT=0``); the virtual-machine run of a
test marked ``vm_slow`` is also marked ``slow``. Tests under ``tests/e2e`` are marked ``e2e``.
"""

import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest

from flexlink import cli
from flexlink.app import config, pipeline

T_SHORT = 10.0  # 2000 samples; the transition keeps the report's fractions of the horizon
HERE = pathlib.Path(__file__).resolve().parent
NUMERICAL = (HERE / "core", HERE / "solvers")  # their tests run with both kinds of kernel
KERNELS = ("compiled", "vm")


def pytest_generate_tests(metafunc):
    if any(pathlib.Path(metafunc.definition.path).is_relative_to(folder) for folder in NUMERICAL):
        metafunc.fixturenames.append("kernels")
        metafunc.parametrize("kernels", KERNELS, indirect=True)


@pytest.fixture
def kernels(request, monkeypatch):
    """``compiled``: the sweeps run compiled C kernels; ``vm``: CasADi's virtual machine (FLEXLINK_JIT=0)."""
    monkeypatch.setenv("FLEXLINK_JIT", "1" if request.param == "compiled" else "0")
    return request.param


@pytest.hookimpl(tryfirst=True)  # before -m deselects the slow ones
def pytest_collection_modifyitems(config, items):
    for item in items:
        path = pathlib.Path(item.path)
        if path.is_relative_to(HERE / "e2e"):
            item.add_marker(pytest.mark.e2e)
        spec = getattr(item, "callspec", None)
        if spec is not None and spec.params.get("kernels") == "vm" and item.get_closest_marker("vm_slow"):
            item.add_marker(pytest.mark.slow)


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


class SolverRan(Exception):
    """Raised by the ``no_solver`` fixture: something was computed."""


@pytest.fixture
def no_solver(monkeypatch):
    """Newton must not run: a mistake must be caught before any computing."""
    from flexlink.solvers import newton

    def refuse(*args, **kwargs):
        raise SolverRan

    monkeypatch.setattr(newton, "solve", refuse)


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


def ctrl_c(args, pattern, settle=0.0, limit=60):
    """Ctrl-C as a terminal sends it: run ``python *args`` from the repository's root in a session of its own,
    read its output until a line matches ``pattern`` (at most ``limit`` s), wait ``settle`` s, then SIGINT its
    whole process group (its workers too). Returns ``(exit status, everything it printed, whether the line
    came)``; a process that outlives 30 s after the signal is killed."""
    proc = subprocess.Popen([sys.executable, *args], cwd=HERE.parent, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)
    lines, matched, t0 = [], False, time.monotonic()
    try:
        while not matched and time.monotonic() - t0 < limit:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            matched = re.search(pattern, line) is not None
        time.sleep(settle)
        os.killpg(proc.pid, signal.SIGINT)
        rest, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, "".join(lines) + rest, matched
